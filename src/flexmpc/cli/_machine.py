"""The OPC UA client options of the commands that talk to a machine (run, tare, identify).

The seven options of the client (``--cert`` ... ``--timeout-s``) are declared once here and put
on a command by :func:`client_options`; the command gets them as one :class:`ClientOptions`.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from flexmpc.cli._options import finite
from flexmpc.errors import InputError

__all__ = ["CertOpt", "KeyOpt", "ServerCertOpt", "UserOpt", "PasswordFileOpt", "InsecureOpt",
           "TimeoutOpt", "TareOpt", "ClientOptions", "DEFAULT_CLIENT", "client_options",
           "open_machine"]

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




@dataclass(frozen=True)
class ClientOptions:
    """The OPC UA client options of one command line (see the ``*Opt`` above for each).

    Attributes
    ----------
    cert, key, server_cert : Path or None
        Client certificate, client private key, server certificate to pin.
    user : str or None
    password_file : Path or None
    insecure : bool
    timeout_s : float
        OPC UA request timeout, s.
    """

    cert: Path | None = None
    key: Path | None = None
    server_cert: Path | None = None
    user: str | None = None
    password_file: Path | None = None
    insecure: bool = False
    timeout_s: float = 1.0

    @property
    def files(self) -> dict[str, Path | None]:
        """The input files, by option (for :func:`~flexmpc.cli._common.check_outputs`)."""
        return {"--cert": self.cert, "--key": self.key, "--server-cert": self.server_cert,
                "--password-file": self.password_file}


#: The options' defaults (the placeholder default of a command's ``client`` parameter).
DEFAULT_CLIENT = ClientOptions()

#: The options of :class:`ClientOptions`, in the order of ``--help``.
_CLIENT_OPTIONS = (("cert", CertOpt), ("key", KeyOpt), ("server_cert", ServerCertOpt),
                   ("user", UserOpt), ("password_file", PasswordFileOpt),
                   ("insecure", InsecureOpt), ("timeout_s", TimeoutOpt))


def client_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Put the OPC UA client options on ``command`` where its parameter ``client`` stands.

    ``--help`` lists the seven options in that place; the command is called with them as one
    ``client: ClientOptions``.  Apply it below ``@app.command``.
    """
    sig = inspect.signature(command)
    params = []
    for p in sig.parameters.values():
        if p.name != "client":
            params.append(p)
            continue
        params += [inspect.Parameter(name, p.kind, annotation=opt,
                                     default=ClientOptions.__dataclass_fields__[name].default)
                   for name, opt in _CLIENT_OPTIONS]

    @functools.wraps(command)
    def with_client(*args: Any, **kwargs: Any) -> Any:
        client = ClientOptions(**{name: kwargs.pop(name) for name, _ in _CLIENT_OPTIONS})
        return command(*args, client=client, **kwargs)

    with_client.__signature__ = sig.replace(parameters=params)  # type: ignore[attr-defined]
    with_client.__annotations__ = {k: v for k, v in command.__annotations__.items()
                                   if k != "client"}
    return with_client


def open_machine(url: str, client: ClientOptions, *, subscribe: bool = True):
    """An :class:`~flexmpc.runtime.opcua_client.OpcUaMachine` for the options (not connected)."""
    from flexmpc.runtime.opcua_client import OpcUaMachine, check_machine_url
    from flexmpc.runtime.security import ClientSecurity, read_password

    check_machine_url(url)
    if client.insecure and (client.user is not None or client.password_file is not None):
        raise InputError(
            "--insecure would send the password in clear text: it takes no --user or "
            "--password-file"
        )
    password = read_password(client.password_file) if client.user is not None else None
    security = ClientSecurity(
        cert_path=client.cert, key_path=client.key, server_cert_path=client.server_cert,
        user=client.user, password=password, insecure=client.insecure,
    )
    from urllib.parse import urlparse

    from flexmpc.runtime.security import resolve_host

    parsed = urlparse(url)
    resolve_host(parsed.hostname, parsed.port, "--machine")  # no such name: exit 2, not a retry
    return OpcUaMachine(url, security=security, timeout_s=client.timeout_s, subscribe=subscribe)
