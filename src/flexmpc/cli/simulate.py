"""``flexmpc simulate``: one run of a controller on the twin."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.errors import InputError

HELP = """One closed-loop (or open-loop) run on the twin; writes metrics as JSON and the trace.

Examples:

  flexmpc simulate --controller constant --u-V 4.75 1.0 --duration-s 5 --json out.json

  flexmpc simulate --plant my_plant.toml --controller constant --u-V 4.5 1.2 --log trace.parquet
"""


def register(app: typer.Typer) -> None:
    @app.command("simulate", help=HELP)
    def simulate(
        controller: Annotated[str, typer.Option(help="controller name, e.g. constant")] = "constant",
        u_v: Annotated[
            tuple[float, float] | None,
            typer.Option("--u-V", help="constant command INNER OUTER, V (controller constant)"),
        ] = None,
        plant: Annotated[Path | None, typer.Option(help="plant parameters, TOML [plant]")] = None,
        reference: Annotated[
            str, typer.Option(help="step, ramp, sine, constant or a CSV profile")
        ] = "constant",
        level_n: Annotated[
            float, typer.Option("--level-N", help="force of --reference constant, N")
        ] = 12.0,
        duration_s: Annotated[
            float | None, typer.Option("--duration-s", help="simulated time, s")
        ] = None,
        seed: Annotated[int, typer.Option(help="seed of the twin's noise and runout")] = 0,
        json_out: Annotated[Path | None, typer.Option("--json", help="metrics JSON")] = None,
        log: Annotated[Path | None, typer.Option(help="trace, .parquet or .csv")] = None,
    ) -> None:
        from flexmpc._io import write_json
        from flexmpc.cli._common import check_output_path, make_twin
        from flexmpc.control.registry import make_controller
        from flexmpc.sim import make_reference, simulate_closed_loop
        from flexmpc.sim.metrics import mean_force_N, peak_to_peak_force_N, rmse_N
        from flexmpc.sim.trace_io import write_trace

        check_output_path(json_out, "--json", (".json",))
        check_output_path(log, "--log", (".parquet", ".csv"))
        if duration_s is not None and not duration_s > 0:
            raise InputError(f"--duration-s must be positive, got {duration_s}")
        twin = make_twin(plant, seed=seed)
        ctrl = make_controller(controller, u_V=u_v)
        ref = make_reference(reference, level_N=level_n)
        result = simulate_closed_loop(twin, ctrl, ref, duration_s, seed=seed)
        summary = {
            "controller": controller,
            "reference": reference,
            "duration_s": float(result.time_s.size * twin.control_period_s),
            "mean_force_N": mean_force_N(result).tolist(),
            "peak_to_peak_force_N": peak_to_peak_force_N(result).tolist(),
            "rmse_N": rmse_N(result).tolist(),
        }
        if log is not None:
            write_trace(result, log)
        if json_out is not None:
            write_json(json_out, summary)
        typer.echo(
            f"mean force {summary['mean_force_N'][0]:.3f} / {summary['mean_force_N'][1]:.3f} N "
            f"(inner / outer), peak-to-peak {summary['peak_to_peak_force_N'][0]:.3f} / "
            f"{summary['peak_to_peak_force_N'][1]:.3f} N"
        )
