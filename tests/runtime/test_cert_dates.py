"""Certificates' validity dates on both sides of the OPC UA link and for the HMI (issue 22, D14),
and the directory a private key is written into (D21)."""

from __future__ import annotations

import asyncio
import datetime as dt
import functools
import os
import stat

import pytest

from flexmpc.cli import main
from flexmpc.errors import InputError
from flexmpc.runtime import opcua_client, security
from flexmpc.runtime.security import ClientSecurity, ServerSecurity, make_self_signed

NOW = dt.datetime(2030, 6, 1, 12, 0, 0, tzinfo=dt.UTC)


def _cert_with_dates(d, name: str, not_before: dt.datetime, not_after: dt.datetime):
    """A certificate and key as `flexmpc certs` makes them, but valid from/to the dates given."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization

    cert_path, key_path = make_self_signed(d, name)
    key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    old = x509.load_der_x509_certificate(cert_path.read_bytes())
    b = (x509.CertificateBuilder().subject_name(old.subject).issuer_name(old.issuer)
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(not_before).not_valid_after(not_after))
    for ext in old.extensions:
        b = b.add_extension(ext.value, critical=ext.critical)
    cert = b.sign(key, hashes.SHA256())
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.DER))
    return cert_path, key_path, cert


@pytest.fixture(scope="module")
def dated(tmp_path_factory):
    d = tmp_path_factory.mktemp("dated")
    now = dt.datetime.now(dt.UTC)
    return {
        "expired": _cert_with_dates(d, "expired", now - dt.timedelta(days=30),
                                    now - dt.timedelta(days=1)),
        "future": _cert_with_dates(d, "future", now + dt.timedelta(days=1),
                                   now + dt.timedelta(days=30)),
        "good": _cert_with_dates(d, "good", now - dt.timedelta(days=1), now + dt.timedelta(days=30)),
    }


def test_the_message_names_both_clocks_and_the_dates(dated):
    *_, cert = dated["expired"]
    why = security.cert_date_problem(cert, now=NOW, what="client certificate")
    assert why.startswith("client certificate has expired")
    assert "this computer's clock reads 2030-06-01 12:00:00 UTC" in why
    assert cert.not_valid_after_utc.strftime("%Y-%m-%d %H:%M:%S UTC") in why
    assert cert.not_valid_before_utc.strftime("%Y-%m-%d %H:%M:%S UTC") in why
    assert "tolerance 300 s" in why
    *_, future = dated["future"]
    assert "not valid yet" in security.cert_date_problem(future)


def test_the_clock_skew_tolerance_is_5_minutes(dated):
    """Within CLOCK_SKEW_S of either date: accepted; beyond: refused."""
    assert security.CLOCK_SKEW_S == 300.0
    *_, cert = dated["good"]
    start, end = cert.not_valid_before_utc, cert.not_valid_after_utc
    for now, ok in ((start - dt.timedelta(seconds=290), True),
                    (start - dt.timedelta(seconds=310), False),
                    (end + dt.timedelta(seconds=290), True),
                    (end + dt.timedelta(seconds=310), False)):
        assert (security.cert_date_problem(cert, now=now) is None) is ok, now
    assert security.cert_date_problem(cert, now=end + dt.timedelta(seconds=310), skew_s=600) is None


@pytest.mark.parametrize("which", ["expired", "future"])
def test_the_server_refuses_a_client_certificate_outside_its_dates(dated, which):
    """D14, server side: the client-certificate validator of the OPC UA server."""
    from asyncua import ua
    from asyncua.common.utils import ServiceError

    from flexmpc.runtime.opcua_server import _client_validator

    cert_path, _, cert = dated[which]
    validate = _client_validator(ServerSecurity(insecure=True))
    app = ua.ApplicationDescription()
    app.ApplicationUri = f"urn:flexmpc:{which}"
    with pytest.raises(ServiceError) as err:
        asyncio.run(validate(cert, app))
    assert err.value.code == ua.StatusCodes.BadCertificateTimeInvalid
    *_, good = dated["good"]
    app.ApplicationUri = "urn:flexmpc:good"
    asyncio.run(validate(good, app))  # dates in range: accepted


@pytest.mark.parametrize("which", ["expired", "future"])
def test_secure_options_refuse_certificates_outside_their_dates(dated, pki, which):
    """D14 at start: a server's or client's own certificate, the pinned server certificate."""
    cert, key, _ = dated[which]
    with pytest.raises(InputError, match="expired|not valid yet"):
        ServerSecurity(cert, key, users={"operator": "pw"})
    with pytest.raises(InputError, match="expired|not valid yet"):
        ClientSecurity(cert, key, server_cert_path=pki["server"][0])
    with pytest.raises(InputError, match="server_cert_path .*(expired|not valid yet)"):
        ClientSecurity(*pki["client"], server_cert_path=cert)


def test_the_client_refuses_a_pinned_server_certificate_that_expired_since(pki, monkeypatch):
    """D14, client side: the pin check before the login, with this computer's clock a year on
    (the pinned certificate was valid when the run started)."""
    from asyncua import ua
    from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

    from flexmpc.runtime.security import cert_der

    server_der = cert_der(pki["server"][0])

    class Probe:
        def __init__(self, *a, **k) -> None:
            pass

        async def connect_and_get_server_endpoints(self):
            ep = ua.EndpointDescription()
            ep.SecurityPolicyUri = SecurityPolicyBasic256Sha256.URI
            ep.SecurityMode = ua.MessageSecurityMode.SignAndEncrypt
            ep.ServerCertificate = server_der
            return [ep]

    import asyncua

    monkeypatch.setattr(asyncua, "Client", Probe)
    sec = ClientSecurity(*pki["client"], server_cert_path=pki["server"][0])
    m = opcua_client.OpcUaMachine("opc.tcp://127.0.0.1:4840", security=sec)
    try:
        asyncio.run(m._check_server_pin())  # valid now: no error
        later = dt.datetime.now(dt.UTC) + dt.timedelta(days=400)
        monkeypatch.setattr(opcua_client, "cert_date_problem",
                            functools.partial(security.cert_date_problem, now=later))
        with pytest.raises(opcua_client.MachineSecurityError, match="has expired.*refusing to log in"):
            asyncio.run(m._check_server_pin())
    finally:
        m.close()


def test_the_hmi_refuses_an_expired_certificate(dated, capsys, monkeypatch):
    """D14 for the HMI's own HTTPS certificate."""
    monkeypatch.setenv("FLEXMPC_HMI_TOKEN", "hmi-test-token-0123456789")
    cert, key, _ = dated["expired"]
    rc = main(["hmi", "--twin", "--controller", "pid", "--host", "0.0.0.0", "--hmi-cert",
               str(cert), "--hmi-key", str(key), "--duration-s", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "--hmi-cert" in err and "has expired" in err and "clock reads" in err


def test_check_cert_dates_reads_a_file(dated):
    cert, _, _ = dated["expired"]
    with pytest.raises(InputError, match="--cert .*has expired"):
        security.check_cert_dates(cert, "--cert")
    security.check_cert_dates(dated["good"][0], "--cert")


# ------------------------------------------------------------------------------------ D21
@pytest.mark.parametrize("mode", [0o755, 0o750, 0o705, 0o770])
def test_a_key_is_never_written_into_a_directory_others_can_read(tmp_path, capsys, mode):
    """D21: as documented, an existing directory open to the group or others is refused (the
    key is not written); a new one is made 0700."""
    out = tmp_path / "open"
    out.mkdir()
    os.chmod(out, mode)
    assert main(["certs", "--out", str(out), "--name", "hmi"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and f"{mode:04o}" in err and "Traceback" not in err
    assert not list(out.iterdir())
    new = tmp_path / "made" / "pki"
    assert main(["certs", "--out", str(new), "--name", "hmi"]) == 0
    assert stat.S_IMODE(new.stat().st_mode) == 0o700
    assert stat.S_IMODE((new / "hmi_key.pem").stat().st_mode) == 0o600
