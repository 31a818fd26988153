"""``flexmpc serve-twin``: the digital twin as an OPC UA machine."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc._limits import RETRACT_V
from flexmpc.cli._options import MAX_RUN_S, PlantOpt, RetractOpt, SeedOpt, duration_opt
from flexmpc.errors import InputError

HELP = """The twin as an OPC UA machine (secure by default).

Command voltages in; forces, status and heartbeat out (docs/runtime.md lists the nodes). Basic256Sha256 Sign&Encrypt with the certificate of --cert/--key and a user (--user, password in $FLEXMPC_OPCUA_PASSWORD or --password-file); bound to 127.0.0.1 unless --host says otherwise. --insecure (security policy None) is for loopback tests only.

Examples:

  flexmpc certs --out pki --name server
  flexmpc certs --out pki --name client

  FLEXMPC_OPCUA_PASSWORD=secret flexmpc serve-twin \\
      --cert pki/server_cert.der --key pki/server_key.pem \\
      --trust pki/client_cert.der --user operator

  flexmpc serve-twin --insecure --lock-step --port 4841
"""


def register(app: typer.Typer) -> None:
    @app.command("serve-twin", help=HELP)
    def serve_twin(
        host: Annotated[str, typer.Option(help="bind address")] = "127.0.0.1",
        port: Annotated[int, typer.Option(help="TCP port", min=1, max=65535)] = 4840,
        plant: PlantOpt = None,
        seed: SeedOpt = 0,
        lock_step: Annotated[
            bool, typer.Option("--lock-step", help="step once per command (tests), not in real time")
        ] = False,
        watchdog_periods: Annotated[
            int, typer.Option(help="periods without a command before the twin retracts itself",
                              min=1, max=100_000)
        ] = 20,
        retract_v: RetractOpt = RETRACT_V,
        cert: Annotated[Path | None, typer.Option(help="server certificate (DER or PEM)")] = None,
        key: Annotated[Path | None, typer.Option(help="server private key (PEM)")] = None,
        trust: Annotated[
            list[Path] | None, typer.Option(help="client certificate to trust (repeatable)")
        ] = None,
        user: Annotated[str | None, typer.Option(help="user name clients log in with")] = None,
        password_file: Annotated[
            Path | None, typer.Option(help="file whose first line is the password")
        ] = None,
        insecure: Annotated[
            bool, typer.Option("--insecure", help="security policy None, anonymous (loopback tests only)")
        ] = False,
        duration_s: duration_opt("stop after this long, s", MAX_RUN_S) = None,
        web_profile: Annotated[
            Path | None,
            typer.Option(help="web set points over time: CSV with time_s, web_speed_mm_per_s, "
                              "web_tension_N (linear between rows)"),
        ] = None,
        start_retracted: Annotated[
            bool, typer.Option("--start-retracted",
                               help="start at the retract command (the roller off the web)")
        ] = False,
        cpu: Annotated[
            int | None, typer.Option(help="pin the server to this CPU, where the OS allows",
                                     min=0, max=4095)
        ] = None,
        extra_delay_periods: Annotated[
            int, typer.Option(help="periods every command waits before the twin gets it, on "
                                   "top of the twin's own delay (tests, what-ifs)", min=0,
                              max=10)
        ] = 0,
    ) -> None:
        from flexmpc.cli._common import make_twin
        from flexmpc.runtime.opcua_server import TwinServer
        from flexmpc.runtime.opcua_server import serve_twin as serve
        from flexmpc.runtime.security import (
            PASSWORD_ENV,
            ServerSecurity,
            read_password,
            resolve_host,
        )

        resolve_host(host, port, "--host", passive=True)  # checked as text, then resolved once
        users = None
        if insecure and (user is not None or password_file is not None):
            raise InputError(
                "--insecure would let clients send the password in clear text: it takes no "
                "--user or --password-file"
            )
        if user is not None:
            if not user or len(user) > 256 or not user.isprintable():
                raise InputError(f"--user must be 1 to 256 printable characters, got {user!r}")
            pw = read_password(password_file)
            if not pw:
                raise InputError(f"--user {user!r} needs a password in ${PASSWORD_ENV} or --password-file")
            users = {user: pw}
        security = ServerSecurity(
            cert_path=cert, key_path=key, trusted_client_certs=tuple(trust or ()), users=users,
            insecure=insecure,
        )
        twin = make_twin(plant, seed=seed)
        lim = twin.input_limits_V
        if not all(lim[c, 0] <= retract_v[c] <= lim[c, 1] for c in range(2)):
            raise InputError(f"--retract-V {retract_v} must lie within the command limits {lim.tolist()} V")
        from flexmpc.runtime.web_profile import WebProfile

        profile = WebProfile.from_csv(web_profile) if web_profile is not None else None
        server = TwinServer(
            twin, host=host, port=port, security=security, lock_step=lock_step,
            watchdog_periods=watchdog_periods, retract_V=retract_v, seed=seed,
            web_profile=profile, start_V=retract_v if start_retracted else None,
            extra_delay_periods=extra_delay_periods,
        )
        if cpu is not None and not lock_step:
            from flexmpc.runtime.realtime import best_scheduling

            granted = best_scheduling(cpu)
            typer.echo(f"scheduling: {granted['policy']}, cpu {granted['cpu']}"
                       + (f" ({'; '.join(granted['notes'])})" if granted["notes"] else ""), err=True)
        mode = "lock-step" if lock_step else "real time"
        sec = "security None (insecure)" if insecure else "Basic256Sha256 Sign&Encrypt"
        try:
            serve(
                server, duration_s,
                announce=lambda line: typer.echo(f"{line} ({mode}, {sec}); Ctrl-C stops", err=True),
            )
        except OSError as exc:  # the address is taken or cannot be bound
            typer.echo(f"flexmpc: serve-twin failed: {server.endpoint}: {exc.strerror or exc}",
                       err=True)
            raise SystemExit(1) from None
