"""``flexmpc hmi``: the operator's web page for a controller running on the twin in real time."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._options import ControllerOpt, LevelOpt, PlantOpt, ReferenceOpt, SeedOpt
from flexmpc.cli.run_spec import RUN_DEFAULTS as _D
from flexmpc.cli.run_spec import RunSpec
from flexmpc.errors import InputError

HELP = """The operator's web page (HMI) for a controller running on the twin, in real time.

The loop runs in this process; the page is served by its own process and shows the forces against their set points, the commands, the supervisor's state and transitions, the alarms, the controller's status counts, the loop's timing and the model. The run starts DISARMED, the roller lifted: nothing touches the web until the operator arms on the page. The operator can arm, disarm, retract (one click, no lock, not an emergency stop), change the set points within --setpoint-range-N and acknowledge alarms. Every request needs the token: $FLEXMPC_HMI_TOKEN (never printed), else one is generated and printed with the page's address. Bound to 127.0.0.1 unless --host says otherwise; off loopback it serves HTTPS (--hmi-cert/--hmi-key from `flexmpc certs`) unless --insecure-http.

For a run on a machine: `flexmpc run ... --hmi [HOST:]PORT` (that run arms at its start, as without the page).

Examples:

  flexmpc identify --out model.npz && flexmpc hmi --twin --model model.npz

  FLEXMPC_HMI_TOKEN=$(openssl rand -hex 16) flexmpc hmi \\
      --twin --model model.npz --port 8051 --duration-s 600
"""


def register(app: typer.Typer) -> None:
    @app.command("hmi", help=HELP)
    def hmi(
        twin: Annotated[bool, typer.Option("--twin", help="run the controller on the embedded twin")] = False,
        model: Annotated[Path | None, typer.Option(help="identified model, .npz")] = None,
        controller: ControllerOpt = "adaptive",
        fallback: Annotated[str, typer.Option(help="fallback controller, or none")] = _D.fallback,
        plant: PlantOpt = None,
        seed: SeedOpt = _D.seed,
        reference: ReferenceOpt = _D.reference,  # until the operator sets a set point
        level_n: LevelOpt = _D.level_N,
        host: Annotated[str, typer.Option(help="bind address of the page")] = "127.0.0.1",
        port: Annotated[int, typer.Option(help="TCP port of the page (0: any free port)")] = 8050,
        setpoint_range_n: Annotated[
            tuple[float, float] | None,
            typer.Option("--setpoint-range-N", help="set points allowed, N (default: the model's force range)"),
        ] = None,
        hmi_cert: Annotated[Path | None, typer.Option(help="HTTPS certificate (flexmpc certs)")] = None,
        hmi_key: Annotated[Path | None, typer.Option(help="HTTPS key (PEM)")] = None,
        insecure_http: Annotated[
            bool, typer.Option("--insecure-http", help="plain HTTP off loopback")
        ] = False,
        duration_s: Annotated[
            float | None, typer.Option("--duration-s", help="run time, s (default: until Ctrl-C)")
        ] = None,
        json_out: Annotated[Path | None, typer.Option("--json", help="summary JSON")] = None,
        log: Annotated[Path | None, typer.Option(help="run log, .parquet (rotated)")] = None,
    ) -> None:
        from flexmpc.cli.run import execute
        from flexmpc.hmi.process import check_port
        from flexmpc.runtime.security import check_host_name

        if not twin:
            raise InputError(
                "flexmpc hmi needs --twin (for a machine: flexmpc run --machine URL ... --hmi PORT)"
            )
        check_port(port)
        check_host_name(host, "--host")
        execute(RunSpec(
            machine="twin", controller=controller, model=model, fallback=fallback,
            reference=reference, level_N=level_n, duration_s=duration_s, plant=plant, seed=seed,
            json_out=json_out, log=log, hmi_host=host, hmi_port=port,
            setpoint_range_N=setpoint_range_n, hmi_cert=hmi_cert, hmi_key=hmi_key,
            insecure_http=insecure_http, arm_at_start=False,
        ))
