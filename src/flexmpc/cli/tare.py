"""``flexmpc tare``: zero the load cells with the roller retracted and the web at running tension."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc._limits import RETRACT_V
from flexmpc.cli._machine import DEFAULT_CLIENT, ClientOptions, client_options, open_machine
from flexmpc.cli._options import RetractOpt, finite

HELP = """Zero the load cells: with the roller retracted and the web at running tension, average the readings and store the offsets (with the time and the web tension) for `flexmpc run --tare`.

The machine is ramped to the retract command first. Refused (exit status 2) when the readings are not steady (spread, drift, a moving web tension) or look like contact.

Example:

  flexmpc tare --machine opc.tcp://127.0.0.1:4840 \\
      --cert pki/client_cert.der --key pki/client_key.pem \\
      --server-cert pki/server_cert.der --user operator --out tare.json
"""


def register(app: typer.Typer) -> None:
    @app.command("tare", help=HELP)
    @client_options
    def tare(
        machine: Annotated[str, typer.Option(help="opc.tcp://HOST:PORT")],
        out: Annotated[Path, typer.Option(help="tare file to write, .json")],
        average_s: Annotated[
            float, typer.Option("--average-s", help="averaging time, s (at most 60)",
                                callback=finite("--average-s", 0.0, 60.0, lo_open=True))
        ] = 2.0,
        max_std_n: Annotated[
            float, typer.Option("--max-std-N", help="largest spread of a cell accepted, N",
                                callback=finite("--max-std-N", 0.0, 5.0, lo_open=True))
        ] = 0.1,
        retract_v: RetractOpt = RETRACT_V,
        client: ClientOptions = DEFAULT_CLIENT,  # --cert ... --timeout-s (client_options)
    ) -> None:
        from flexmpc.cli._common import check_outputs
        from flexmpc.runtime.machine import MachineConnectionError
        from flexmpc.runtime.tare import TareLimits, measure_tare

        check_outputs(client.files, {"--out": (out, (".json",))})
        target = open_machine(machine, client)
        try:
            t = measure_tare(target, limits=TareLimits(duration_s=average_s, max_std_N=max_std_n),
                             retract_V=retract_v, name=machine)
        except MachineConnectionError as exc:
            typer.echo(f"flexmpc: tare failed: {exc}", err=True)
            raise SystemExit(1) from None
        finally:
            target.close()
        t.save(out)
        tens = "not reported" if t.web_tension_N is None else f"{t.web_tension_N:.2f} N"
        typer.echo(
            f"tare {t.offsets_N[0]:+.3f} / {t.offsets_N[1]:+.3f} N (spread {t.std_N[0]:.3f} / "
            f"{t.std_N[1]:.3f} N over {t.samples} readings; web tension {tens}) -> {out}"
        )
