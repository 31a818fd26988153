"""The OPC UA link refuses what would leak a login or trust a stranger (issue 13, items 2, 5, 9)."""

from __future__ import annotations

import asyncio
import time

import pytest

from flexmpc.cli import main
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime.opcua_client import MachineSecurityError, OpcUaMachine
from flexmpc.runtime.opcua_server import TwinServer
from flexmpc.runtime.security import ClientSecurity, ServerSecurity

USERS = {"operator": "correct horse"}


def _server(pki, port):
    cert, key = pki["server"]
    sec = ServerSecurity(cert, key, trusted_client_certs=(pki["client"][0],), users=USERS)
    return TwinServer(FlexurePrinterTwin(seed=0), port=port, security=sec, lock_step=True)


def test_insecure_refuses_a_login_on_both_sides(pki, capsys):
    with pytest.raises(InputError, match="clear text"):
        ClientSecurity(user="operator", password="pw", insecure=True)
    with pytest.raises(InputError, match="clear text"):
        ServerSecurity(users=USERS, insecure=True)
    rc = main(["run", "--machine", "opc.tcp://127.0.0.1:4999", "--insecure", "--user", "operator",
               "--controller", "constant", "--u-V", "4.75", "1.0", "--duration-s", "1"])
    assert rc == 2 and "clear text" in capsys.readouterr().err
    rc = main(["serve-twin", "--insecure", "--user", "operator", "--port", "4999",
               "--duration-s", "0.1"])
    assert rc == 2 and "clear text" in capsys.readouterr().err


def test_a_secure_client_needs_a_pinned_server_certificate(pki, capsys, monkeypatch):
    cert, key = pki["client"]
    with pytest.raises(InputError, match="server_cert_path"):
        ClientSecurity(cert, key, None, "operator", "correct horse")
    monkeypatch.setenv("FLEXMPC_OPCUA_PASSWORD", "correct horse")
    rc = main(["run", "--machine", "opc.tcp://127.0.0.1:9", "--cert", str(cert), "--key",
               str(key), "--user", "operator", "--controller", "constant", "--u-V", "4.75", "1.0"])
    assert rc == 2 and "--server-cert" in capsys.readouterr().err


def test_a_key_that_is_not_the_certificates_is_refused(pki, capsys, monkeypatch):
    monkeypatch.setenv("FLEXMPC_OPCUA_PASSWORD", "correct horse")
    with pytest.raises(InputError, match="not the private key"):
        ClientSecurity(pki["client"][0], pki["intruder"][1], pki["server"][0], "operator", "x")
    with pytest.raises(InputError, match="not the private key"):
        ServerSecurity(pki["server"][0], pki["client"][1], users=USERS)
    rc = main(["serve-twin", "--cert", str(pki["server"][0]), "--key", str(pki["client"][1]),
               "--user", "operator", "--duration-s", "0.1"])
    assert rc == 2 and "not the private key" in capsys.readouterr().err


@pytest.mark.parametrize("what", ["cert", "key", "password-file"])
@pytest.mark.parametrize("content", [b"\xff\xfe\x00garbage" * 10, b"", None])
def test_bad_credential_files_exit_2(pki, tmp_path, capsys, monkeypatch, what, content):
    monkeypatch.setenv("FLEXMPC_OPCUA_PASSWORD", "correct horse")
    bad = tmp_path / "bad"
    if content is None:
        bad.mkdir()
    else:
        bad.write_bytes(content)
    args = {"cert": str(pki["server"][0]), "key": str(pki["server"][1])}
    args[what] = str(bad)
    argv = ["serve-twin", "--cert", args["cert"], "--key", args["key"], "--user", "operator",
            "--duration-s", "0.1", "--port", "4998"]
    if what == "password-file":
        argv += ["--password-file", str(bad)]
    rc = main(argv)
    assert rc == 2, capsys.readouterr().err
    assert f"--{what}" in capsys.readouterr().err


@pytest.mark.network
@pytest.mark.wallclock  # a wrong pin must fail in bounded real time, not hang
def test_a_wrong_pin_is_named_before_any_login(pki, port, server_thread):
    with server_thread(_server(pki, port)):
        cert, key = pki["client"]
        sec = ClientSecurity(cert, key, pki["intruder"][0], "operator", "correct horse")
        m = OpcUaMachine(f"opc.tcp://127.0.0.1:{port}", security=sec, timeout_s=1.0)
        try:
            t0 = time.monotonic()
            with pytest.raises(MachineSecurityError, match="not the pinned server certificate") as err:
                m.connect()
            assert time.monotonic() - t0 < 10
            assert "no answer" not in str(err.value)
        finally:
            m.close()


@pytest.mark.network
def test_run_with_a_wrong_pin_fails_with_a_clear_message(pki, port, server_thread, capsys,
                                                          monkeypatch):
    monkeypatch.setenv("FLEXMPC_OPCUA_PASSWORD", "correct horse")
    with server_thread(_server(pki, port)):
        rc = main(["run", "--machine", f"opc.tcp://127.0.0.1:{port}",
                   "--cert", str(pki["client"][0]), "--key", str(pki["client"][1]),
                   "--server-cert", str(pki["intruder"][0]), "--user", "operator",
                   "--controller", "constant", "--u-V", "4.75", "1.0", "--duration-s", "0.5"])
    err = capsys.readouterr().err
    assert rc == 1 and "not the pinned server certificate" in err and "SHA-256" in err


@pytest.mark.network
def test_server_refuses_a_client_whose_uri_is_not_its_certificates(pki, port, server_thread):
    """OPC UA Part 4: the ApplicationUri of CreateSession must be the certificate's URI."""
    from asyncua import Client, ua
    from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

    async def connect(uri: str) -> None:
        client = Client(f"opc.tcp://127.0.0.1:{port}", timeout=2.0)
        client.application_uri = uri
        await client.set_security(
            SecurityPolicyBasic256Sha256, certificate=str(pki["client"][0]),
            private_key=str(pki["client"][1]), server_certificate=str(pki["server"][0]),
            mode=ua.MessageSecurityMode.SignAndEncrypt,
        )
        client.set_user("operator")
        client.set_password("correct horse")
        await client.connect()
        await client.disconnect()

    with server_thread(_server(pki, port)):
        asyncio.run(asyncio.wait_for(connect("urn:flexmpc:client"), 20))  # its own URI: admitted
        with pytest.raises(Exception) as err:  # noqa: B017 - asyncua raises several kinds
            asyncio.run(asyncio.wait_for(connect("urn:someone:else"), 20))
        assert "BadCertificateUriInvalid" in repr(err.value) or "UriInvalid" in str(err.value)


@pytest.mark.parametrize("host", ["bad host", "a/b", "-x", "x" * 64, "ä.example", "a..b", ""])
def test_odd_host_names_are_refused_by_certs(tmp_path, capsys, host):
    rc = main(["certs", "--out", str(tmp_path / "pki"), "--host", host])
    assert rc == 2 and "--host" in capsys.readouterr().err
    assert not (tmp_path / "pki" / "server_key.pem").exists()
