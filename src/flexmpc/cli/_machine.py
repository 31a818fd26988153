"""The OPC UA client options of the commands that talk to a machine (run, tare, identify)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._options import finite
from flexmpc.errors import InputError

__all__ = ["CertOpt", "KeyOpt", "ServerCertOpt", "UserOpt", "PasswordFileOpt", "InsecureOpt",
           "TimeoutOpt", "TareOpt", "open_machine"]

CertOpt = Annotated[Path | None, typer.Option(help="client certificate (DER or PEM)")]
KeyOpt = Annotated[Path | None, typer.Option(help="client private key (PEM)")]
ServerCertOpt = Annotated[
    Path | None, typer.Option(help="server certificate to pin (required unless --insecure)")
]
UserOpt = Annotated[str | None, typer.Option(help="OPC UA user name")]
PasswordFileOpt = Annotated[Path | None, typer.Option(help="file whose first line is the password")]
InsecureOpt = Annotated[
    bool, typer.Option("--insecure", help="security policy None, no login (loopback tests only)")
]
TimeoutOpt = Annotated[
    float, typer.Option(help="OPC UA request timeout, s (at most 60)",
                        callback=finite("--timeout-s", 0.0, 60.0, lo_open=True))
]
TareOpt = Annotated[Path | None, typer.Option(help="zero offsets of `flexmpc tare`, .json")]


def open_machine(url: str, *, cert, key, server_cert, user, password_file, insecure: bool,
                 timeout_s: float, subscribe: bool = True):
    """An :class:`~flexmpc.runtime.opcua_client.OpcUaMachine` for the options (not connected)."""
    from flexmpc.runtime.opcua_client import OpcUaMachine, check_machine_url
    from flexmpc.runtime.security import ClientSecurity, read_password

    check_machine_url(url)
    if insecure and (user is not None or password_file is not None):
        raise InputError(
            "--insecure would send the password in clear text: it takes no --user or "
            "--password-file"
        )
    password = read_password(password_file) if user is not None else None
    security = ClientSecurity(
        cert_path=cert, key_path=key, server_cert_path=server_cert, user=user,
        password=password, insecure=insecure,
    )
    return OpcUaMachine(url, security=security, timeout_s=timeout_s, subscribe=subscribe)
