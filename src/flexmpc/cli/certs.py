"""``flexmpc certs``: a self-signed certificate and key for the OPC UA link."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

HELP = """A self-signed certificate and key for the OPC UA link.

Writes NAME_cert.der and NAME_key.pem for Basic256Sha256; the application URI is urn:flexmpc:NAME. The key is written with mode 0600 into a directory of mode 0700 (created if missing; an existing one that the group or others may read or write is refused), never through a planted file or link.

Examples:

  flexmpc certs --out pki --name server

  flexmpc certs --out pki --name client --host 127.0.0.1 \\
      --host printer.local --days 90
"""


def register(app: typer.Typer) -> None:
    @app.command("certs", help=HELP)
    def certs(
        out: Annotated[Path, typer.Option(help="output directory")] = Path("pki"),
        name: Annotated[str, typer.Option(help="application name (server, client, ...)")] = "server",
        host: Annotated[
            list[str] | None,
            typer.Option(help="host name or IP address to name (repeatable)"),
        ] = None,
        days: Annotated[int, typer.Option(help="validity, days", min=1, max=3650)] = 365,
        force: Annotated[bool, typer.Option(help="replace existing files")] = False,
    ) -> None:
        from flexmpc.runtime.security import make_self_signed

        hosts = tuple(host) if host else ("127.0.0.1", "localhost")
        cert, key = make_self_signed(out, name, hosts=hosts, days=days, overwrite=force)
        typer.echo(f"wrote {cert} and {key} (application URI urn:flexmpc:{name})")
