"""``flexmpc simulate``: one run of a controller on the twin."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._options import (
    MAX_SIMULATE_S,
    ConfigOpt,
    ControllerOpt,
    LevelOpt,
    ModelOpt,
    PlantOpt,
    ReferenceOpt,
    SeedOpt,
    SettleOpt,
    UOpt,
    duration_opt,
)
from flexmpc.errors import InputError

HELP = """One closed-loop (or open-loop) run on the twin; writes metrics as JSON, the trace and the
tracking figure.

Examples:

  flexmpc simulate --model m.npz --controller adaptive --reference constant \\
      --duration-s 170 --json out.json

  flexmpc simulate --model m.npz --controller nnmpc --reference step \\
      --log trace.parquet

  flexmpc simulate --model m.npz --controller adaptive --config ctrl.toml \\
      --plant stiff.toml

  flexmpc simulate --controller pid --reference profile.csv

  flexmpc simulate --controller pid --reference step --figure run.png

  flexmpc simulate --controller constant --u-V 4.75 1.0 --duration-s 5 \\
      --json out.json

--config C.toml holds a table named controller with settings (e.g. bias_gain = 0.2,
iterations = 50, warm_start = true); unknown keys are refused.

--figure writes a new PNG (an existing file is never replaced; its directory must exist): the
forces against the reference, the tracking error (reference minus measured force) and the
commands, per end.
"""


def register(app: typer.Typer) -> None:
    @app.command("simulate", help=HELP)
    def simulate(
        controller: ControllerOpt = "constant",
        model: ModelOpt = None,
        u_v: UOpt = None,
        plant: PlantOpt = None,
        config: ConfigOpt = None,
        reference: ReferenceOpt = "constant",
        level_n: LevelOpt = 12.0,
        duration_s: duration_opt("simulated time, s (default: the reference's)",
                                 MAX_SIMULATE_S) = None,
        settle_s: SettleOpt = 0.0,
        seed: SeedOpt = 0,
        json_out: Annotated[Path | None, typer.Option("--json", help="metrics JSON")] = None,
        log: Annotated[Path | None, typer.Option(help="trace, .parquet or .csv")] = None,
        figure: Annotated[
            Path | None,
            typer.Option(help="tracking figure of the run with its error panel, a new .png"),
        ] = None,
    ) -> None:
        from flexmpc._io import write_json
        from flexmpc.cli._common import (
            check_new_output,
            check_outputs,
            load_controller_config,
            load_model,
            load_reference,
            make_twin,
            reachable_force_N,
            reference_file,
        )
        from flexmpc.control.registry import make_controller
        from flexmpc.sim import simulate_closed_loop
        from flexmpc.sim.metrics import summary
        from flexmpc.sim.trace_io import write_trace

        check_outputs(
            {"--model": model, "--plant": plant, "--config": config,
             "--reference": reference_file(reference)},
            {"--json": (json_out, (".json",)), "--log": (log, (".parquet", ".csv")),
             "--figure": (figure, (".png",))},
        )
        check_new_output(figure, "--figure", (".png",))
        twin = make_twin(plant, seed=seed)
        ref = load_reference(reference, level_n, reachable_force_N(twin))
        ctrl = make_controller(
            controller, model=load_model(model), config=load_controller_config(config), u_V=u_v,
            input_limits_V=twin.input_limits_V, control_period_s=twin.control_period_s,
        )
        if duration_s is None and ref.duration_s > MAX_SIMULATE_S:
            raise InputError(
                f"--reference {reference!r} lasts {ref.duration_s:g} s; give --duration-s (at "
                f"most {MAX_SIMULATE_S:g} s)"
            )
        if duration_s is not None and duration_s < twin.control_period_s:
            raise InputError(
                f"--duration-s {duration_s!r} is shorter than one control period "
                f"({twin.control_period_s} s)"
            )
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
        if figure is not None:
            from flexmpc.report.figures import save_figure

            twin_words = "fast" if plant is None else str(plant)
            title = f"Closed loop on the twin ({twin_words}): {controller}, {reference} reference"
            save_figure(result.plot(title=title), figure, exclusive=True)
        typer.echo(
            f"{controller} on {reference}: RMSE {out['rmse_N'][0]:.4f} / {out['rmse_N'][1]:.4f} N "
            f"(inner / outer), mean force {out['mean_force_N'][0]:.3f} / "
            f"{out['mean_force_N'][1]:.3f} N, peak-to-peak {out['peak_to_peak_force_N'][0]:.3f} / "
            f"{out['peak_to_peak_force_N'][1]:.3f} N, step time median "
            f"{out['solve_time_us']['median']:.0f} us"
        )
