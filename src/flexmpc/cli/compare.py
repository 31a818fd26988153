"""``flexmpc compare``: every controller on step, ramp and sine (the paper's Table IV)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from flexmpc.cli._options import PlantOpt, SeedOpt, SettleOpt
from flexmpc.cli._times import time_help
from flexmpc.control.specs import CONTROLLER_SPECS, TABLE4_CONTROLLERS
from flexmpc.errors import InputError

#: What --controllers may name: every closed-loop controller (not the open-loop constant).
COMPARABLE = tuple(n for n, s in CONTROLLER_SPECS.items() if s.family != "open-loop")

HELP = """Run every controller on the step, ramp and sine references on the twin and write
Table IV (RMSE per controller and reference) as JSON.

""" + time_help("compare") + """

Examples:

  flexmpc compare --model m.npz --json table4.json

  flexmpc compare --model m.npz --plant stiff.toml --json table4.json \\
      --figure figs9_11.png

  flexmpc compare --model m.npz --controllers pid,adaptive --json t.json

  flexmpc compare --model m.npz --pid-gains gains.json --json t.json

  flexmpc compare --model m_cal.npz --plant calibrated \\
      --pid-gains calibrated --json t.json

--plant takes a variant name (fast, calibrated) or a TOML file; --pid-gains the JSON of
flexmpc tune-pid, or fast / calibrated for the shipped gains tuned on that variant (default:
those of the --plant variant, fast for a TOML file).
"""


def register(app: typer.Typer) -> None:
    @app.command("compare", help=HELP)
    def compare(
        model: Annotated[Path, typer.Option(help="identified model, .npz")],
        json_out: Annotated[Path, typer.Option("--json", help="Table IV JSON to write")],
        plant: PlantOpt = None,
        pid_gains: Annotated[
            Path | None, typer.Option(help="gains of pid / pid-ff from flexmpc tune-pid, JSON")
        ] = None,
        controllers: Annotated[
            str | None, typer.Option(help="comma-separated names among " + ", ".join(COMPARABLE)
                                     + " (default: Table IV's, " + ", ".join(TABLE4_CONTROLLERS)
                                     + ")")
        ] = None,
        seed: SeedOpt = 0,
        settle_s: SettleOpt = 1.0,
        figure: Annotated[
            Path | None, typer.Option(help="PNG like Figs. 9-11 (adaptive vs standard)")
        ] = None,
    ) -> None:
        from flexmpc._io import write_json
        from flexmpc.cli._common import check_outputs, load_model, load_plant_params
        from flexmpc.sim.compare import compare_controllers, format_table4

        check_outputs({"--model": model, "--plant": plant},
                      {"--json": (json_out, (".json",)), "--figure": (figure, (".png",))})
        names = TABLE4_CONTROLLERS
        if controllers is not None:
            names = tuple(n.strip() for n in controllers.split(",") if n.strip())
            bad = [n for n in names if n not in COMPARABLE]
            if bad or not names:
                raise InputError(
                    f"--controllers {controllers!r}: {', '.join(bad) or 'empty'} not among "
                    f"{', '.join(COMPARABLE)}"
                )
        params = load_plant_params(plant)
        # lazy: the tuning module loads only when the command runs
        from flexmpc.tuning.pid_tuner import gains_configs, gains_for_plant, load_gains

        gains = pid_gains if pid_gains is not None else gains_for_plant(plant)
        configs = None if gains is None else gains_configs(load_gains(gains))
        net = load_model(model)
        if net is None:
            raise InputError("--model is required")

        def on_run(run: Any, summ: dict) -> None:
            typer.echo(f"  {run.row.label:18s} {run.reference_name:5s} "
                       f"({run.reference.duration_s:g} s) RMSE {summ['rmse_mean_N']:.4f} N",
                       err=True)

        comp = compare_controllers(net, params=params, controllers=names, seed=seed,
                                   settle_s=settle_s, configs=configs, on_run=on_run)
        write_json(json_out, comp.to_json())
        if figure is not None:
            from flexmpc.report.tracking import plot_tracking

            plot_tracking(comp.results, figure)
        typer.echo(format_table4(comp.table4))
