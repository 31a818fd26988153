"""``flexmpc tune-pid``: the PID baselines' gains by closed-loop optimisation on the twin."""

from __future__ import annotations

import shlex
import time
from pathlib import Path
from typing import Annotated

import typer

from flexmpc.cli._options import PlantOpt
from flexmpc.cli._times import time_help
from flexmpc.errors import InputError

HELP = """Tune every gain of the shipped PID class (per end: kp, ki, kd; for pid-2dof also the
set-point weights and the feedforward's lag) for pid, pid-ff and pid-2dof by Nelder-Mead from a
SIMC start, on the mean RMSE over step, ramp, sine and constant references and several twin
seeds, with the same number of evaluations each; write the gains as JSON for
compare/reproduce --pid-gains.

Under the requirements the gains of the controllers in --delay-margin-controllers (default:
all tuned) must keep the loop stable with --delay-margin-periods (default 1) more periods of
loop delay than the plant's (RMSE at most 2x on every reference, every step's error within
max(10 % of the step, 0.1 N) from 1 s after it), and keep the true contact force's step
overshoot within --max-overshoot-pct (default 30 %); the unconstrained tuning is written beside
them. 0 turns a requirement off.

""" + time_help("tune-pid") + """

Examples:

  flexmpc tune-pid --json gains.json

  flexmpc tune-pid --json gains.json --plant calibrated --seeds 0,1,2 \\
      --max-evaluations 300

  flexmpc tune-pid --json gains.json --controllers pid --duration-s 5
"""


def _ints(text: str, option: str) -> tuple[int, ...]:
    try:
        vals = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise InputError(f"{option} {text!r} must be comma-separated integers") from None
    if not vals or any(v < 0 for v in vals):
        raise InputError(f"{option} {text!r} must name at least one seed >= 0")
    return vals


def register(app: typer.Typer) -> None:
    @app.command("tune-pid", help=HELP)
    def tune_pid(
        json_out: Annotated[Path, typer.Option("--json", help="gains JSON to write")],
        plant: PlantOpt = None,
        controllers: Annotated[
            str, typer.Option(help="comma-separated: pid, pid-ff, pid-2dof")
        ] = "pid,pid-ff,pid-2dof",
        seeds: Annotated[str, typer.Option(help="twin seeds of the objective")] = "0,1,2",
        references: Annotated[
            str, typer.Option(help="references of the objective")
        ] = "step,ramp,sine,constant",
        duration_s: Annotated[
            float, typer.Option("--duration-s", help="record length of each run, s")
        ] = 10.0,
        max_evaluations: Annotated[
            int, typer.Option(help="closed-loop objective evaluations per controller and search")
        ] = 240,
        delay_margin_periods: Annotated[
            int, typer.Option(help="extra loop delay the gains must stand, periods (0: none)")
        ] = 1,
        delay_margin_controllers: Annotated[
            str, typer.Option(help="comma-separated: the controllers tuned under the "
                                   "requirements (of those tuned; default all)")
        ] = "",
        max_overshoot_pct: Annotated[
            float, typer.Option(help="true-force step overshoot bound, % (0: none)")
        ] = 30.0,
        preview_steps: Annotated[
            int, typer.Option(help="reference samples pid-2dof is given (0: the MPC's horizon)")
        ] = 0,
        chain_filter_s: Annotated[
            float, typer.Option("--chain-filter-s",
                                help="sensor filter time constant pid-2dof inverts, s (0: none)")
        ] = 0.0,
    ) -> None:
        # lazy: the command's modules load only when it runs (fast --help)
        from flexmpc._io import write_json
        plant = None if plant is None else str(plant)  # recorded as given
        from flexmpc.cli._common import check_output_path, load_plant_params
        from flexmpc.plant import FlexurePrinterTwin
        from flexmpc.sim.references import REFERENCE_NAMES
        from flexmpc.tuning.delay_margin import twin_factory
        from flexmpc.tuning.pid_tuner import (
            TUNED_CONTROLLERS,
            TuningObjective,
            gains_document,
            tune_pid_gains,
        )

        check_output_path(json_out, "--json", (".json",))
        if json_out.exists():
            raise InputError(f"--json {str(json_out)!r} exists; it is not overwritten")
        names = tuple(n.strip() for n in controllers.split(",") if n.strip())
        bad = [n for n in names if n not in TUNED_CONTROLLERS]
        if bad or not names:
            raise InputError(f"--controllers {controllers!r}: allowed {', '.join(TUNED_CONTROLLERS)}")
        refs = tuple(r.strip() for r in references.split(",") if r.strip())
        bad = [r for r in refs if r not in REFERENCE_NAMES]
        if bad or not refs:
            raise InputError(f"--references {references!r}: allowed {', '.join(REFERENCE_NAMES)}")
        if not (duration_s > 0 and duration_s < 1e4):
            raise InputError(f"--duration-s must be a positive time below 1e4 s, got {duration_s}")
        if not 1 <= max_evaluations <= 100_000:
            raise InputError(f"--max-evaluations must be in 1..100000, got {max_evaluations}")
        if not 0 <= delay_margin_periods <= 10:
            raise InputError(f"--delay-margin-periods must be in 0..10, got {delay_margin_periods}")
        margin_names = tuple(n.strip() for n in delay_margin_controllers.split(",") if n.strip())
        margin_names = margin_names or names
        bad = [n for n in margin_names if n not in TUNED_CONTROLLERS]
        if bad:
            raise InputError(f"--delay-margin-controllers {delay_margin_controllers!r}: allowed "
                             f"{', '.join(TUNED_CONTROLLERS)}")
        margin_names = tuple(n for n in margin_names if n in names)  # those tuned in this run
        if not 0 <= max_overshoot_pct < 1e3:
            raise InputError(f"--max-overshoot-pct must be in [0, 1000), got {max_overshoot_pct}")
        if max_overshoot_pct and "step" not in refs:
            raise InputError("--max-overshoot-pct needs the step reference among --references "
                             f"{references!r} (or 0)")
        if not 0 <= preview_steps <= 100:
            raise InputError(f"--preview-steps must be in 0..100, got {preview_steps}")
        if not 0 <= chain_filter_s <= 1:
            raise InputError(f"--chain-filter-s must be a time in [0, 1] s, got {chain_filter_s}")
        params = load_plant_params(plant)
        objective = TuningObjective(references=refs, seeds=_ints(seeds, "--seeds"),
                                    duration_s=float(duration_s))

        def on_eval(name: str, i: int, score: float) -> None:
            if i % 10 == 0:
                typer.echo(f"  {name:7s} evaluation {i:4d}  objective {score:.5f} N", err=True)

        t0 = time.perf_counter()
        results = tune_pid_gains(lambda s: FlexurePrinterTwin(params, seed=s),
                                 objective=objective, controllers=names,
                                 max_evaluations=max_evaluations, on_evaluation=on_eval,
                                 required_margin_periods=delay_margin_periods,
                                 make_delayed_plant=twin_factory(params),
                                 margin_controllers=margin_names,
                                 max_overshoot_pct=max_overshoot_pct or None,
                                 preview_steps=preview_steps or None,
                                 chain_filter_s=float(chain_filter_s))
        parts = ["flexmpc", "tune-pid", "--json", str(json_out)]
        if plant is not None:
            parts += ["--plant", plant]
        parts += ["--controllers", ",".join(names), "--seeds", seeds, "--references",
                  ",".join(refs), "--duration-s", f"{duration_s:g}", "--max-evaluations",
                  str(max_evaluations), "--delay-margin-periods", str(delay_margin_periods),
                  "--max-overshoot-pct", f"{max_overshoot_pct:g}"]
        if delay_margin_periods or max_overshoot_pct:
            parts += ["--delay-margin-controllers", ",".join(margin_names)]
        if "pid-2dof" in names:
            parts += ["--preview-steps", str(preview_steps), "--chain-filter-s",
                      f"{chain_filter_s:g}"]
        command = " ".join(shlex.quote(a) for a in parts)
        doc = gains_document(results, objective, plant=plant or "fast", command=command,
                             elapsed_s=time.perf_counter() - t0)
        write_json(json_out, doc)
        for name, r in results.items():
            c = r.config
            typer.echo(f"{name}: objective {r.score_N:.5f} N (SIMC start {r.start_score_N:.5f} N)"
                       f"  kp {c.kp_V_per_N}  ki {c.ki_V_per_N_s}  kd {c.kd_V_s_per_N}")
            if r.required_margin_periods or r.max_overshoot_pct is not None:
                u = r.unconstrained
                verdict = "meets" if r.meets_requirement else "MISSES"
                typer.echo(f"  {verdict} the requirements (+{r.required_margin_periods} period "
                           f"delay, true-force overshoot <= {r.max_overshoot_pct} %: "
                           f"{r.overshoot_pct:.1f} %)"
                           + ("" if r.tuned_under_requirement else " (not tuned under it)")
                           + ("" if u is None or u.config == c else
                              f"; unconstrained objective {u.score_N:.5f} N, meets it: "
                              f"{u.meets_requirement}"))
                if r.tuned_under_requirement and not r.meets_requirement:
                    typer.echo(f"warning: no gains evaluated for {name} met the "
                               "requirements; the unconstrained tuning is written", err=True)
