"""``flexmpc simulate``: one run of a controller on the twin."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.errors import InputError

HELP = """One closed-loop (or open-loop) run on the twin; writes metrics as JSON and the trace.

Examples:

  flexmpc simulate --model m.npz --controller adaptive --reference constant --duration-s 170 --json out.json

  flexmpc simulate --model m.npz --controller nnmpc --reference step --log trace.parquet

  flexmpc simulate --model m.npz --controller adaptive --config ctrl.toml --plant stiff.toml

  flexmpc simulate --controller pid --reference profile.csv

  flexmpc simulate --controller constant --u-V 4.75 1.0 --duration-s 5 --json out.json

--config C.toml holds a table named controller with settings (e.g. bias_gain = 0.2,
iterations = 50, warm_start = true); unknown keys are refused.
"""


def load_controller_config(path: Path | None) -> dict:
    """The ``[controller]`` table of ``--config C.toml`` (empty if ``None``)."""
    if path is None:
        return {}
    import tomllib

    if not path.exists():
        raise InputError(f"--config {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"--config {str(path)!r} is not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"controller"})
    if unknown:
        raise InputError(f"--config {str(path)!r}: unknown table(s) {', '.join(unknown)}; "
                         "only [controller] is read")
    table = data.get("controller", {})
    if not isinstance(table, dict):
        raise InputError(f"--config {str(path)!r}: [controller] must be a table")
    return table


def load_model(path: Path | None):
    """The model of ``--model M.npz`` (``None`` if not given)."""
    if path is None:
        return None
    from flexmpc.ident import NarxNet

    if not path.exists():
        raise InputError(f"--model {str(path)!r} does not exist")
    return NarxNet.load(path)


def register(app: typer.Typer) -> None:
    @app.command("simulate", help=HELP)
    def simulate(
        controller: Annotated[
            str, typer.Option(help="controller name: adaptive, nnmpc, pid, constant, ...")
        ] = "constant",
        model: Annotated[
            Path | None, typer.Option(help="identified model, .npz (MPC controllers)")
        ] = None,
        u_v: Annotated[
            tuple[float, float] | None,
            typer.Option("--u-V", help="constant command INNER OUTER, V (controller constant)"),
        ] = None,
        plant: Annotated[Path | None, typer.Option(help="plant parameters, TOML [plant]")] = None,
        config: Annotated[
            Path | None, typer.Option(help="controller settings, TOML [controller]")
        ] = None,
        reference: Annotated[
            str, typer.Option(help="step, ramp, sine, constant or a CSV profile")
        ] = "constant",
        level_n: Annotated[
            float, typer.Option("--level-N", help="force of --reference constant, N")
        ] = 12.0,
        duration_s: Annotated[
            float | None,
            typer.Option("--duration-s", help="simulated time, s (default: the reference's)"),
        ] = None,
        settle_s: Annotated[
            float,
            typer.Option("--settle-s", help="unrecorded settling on the first reference value, s"),
        ] = 0.0,
        seed: Annotated[int, typer.Option(help="seed of the twin's noise and runout")] = 0,
        json_out: Annotated[Path | None, typer.Option("--json", help="metrics JSON")] = None,
        log: Annotated[Path | None, typer.Option(help="trace, .parquet or .csv")] = None,
    ) -> None:
        from flexmpc._io import write_json
        from flexmpc.cli._common import check_output_path, make_twin
        from flexmpc.control.registry import make_controller
        from flexmpc.sim import make_reference, simulate_closed_loop
        from flexmpc.sim.metrics import summary
        from flexmpc.sim.trace_io import write_trace

        check_output_path(json_out, "--json", (".json",))
        check_output_path(log, "--log", (".parquet", ".csv"))
        if duration_s is not None and not duration_s > 0:
            raise InputError(f"--duration-s must be positive, got {duration_s}")
        if not settle_s >= 0:
            raise InputError(f"--settle-s must be >= 0, got {settle_s}")
        twin = make_twin(plant, seed=seed)
        ctrl = make_controller(
            controller, model=load_model(model), config=load_controller_config(config), u_V=u_v,
            input_limits_V=twin.input_limits_V, control_period_s=twin.control_period_s,
        )
        ref = make_reference(reference, level_N=level_n)
        result = simulate_closed_loop(twin, ctrl, ref, duration_s, seed=seed, settle_s=settle_s)
        out = {
            "controller": controller,
            "reference": reference,
            "duration_s": float(result.time_s.size * twin.control_period_s),
            **summary(result),
        }
        if log is not None:
            write_trace(result, log)
        if json_out is not None:
            write_json(json_out, out)
        typer.echo(
            f"{controller} on {reference}: RMSE {out['rmse_N'][0]:.4f} / {out['rmse_N'][1]:.4f} N "
            f"(inner / outer), mean force {out['mean_force_N'][0]:.3f} / "
            f"{out['mean_force_N'][1]:.3f} N, peak-to-peak {out['peak_to_peak_force_N'][0]:.3f} / "
            f"{out['peak_to_peak_force_N'][1]:.3f} N, step time median "
            f"{out['solve_time_us']['median']:.0f} us"
        )
