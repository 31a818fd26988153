"""The delay-margin benchmark: every default controller on every machine, one period and more of
loop delay beyond the design.

Controllers: ``adaptive``, ``pid`` with the gains ``run`` gives it on that machine (those tuned
for the machine's loop delay, :func:`flexmpc.tuning.pid_tuner.pid_configs_for_loop`: the
registry's on a loop delay of 1, the calibrated twin's shipped gains on 2) and the supervisor's
fallback (the same ``pid``: its rows are ``pid``'s); on the calibrated twin also ``pid`` with the
registry's gains, tuned for a loop delay of 1. Machines: the nominal fast twin, the calibrated twin and the machines of the
working-space matrix (``flexmpc.experiments.working_space.PLANTS``, overrides of the fast twin).
Each cell is :func:`flexmpc.tuning.delay_margin.delay_margin`: the step, ramp, sine and constant
references at the design delay and at +1 ... +``--max-extra`` periods; the requirement is a
margin of at least 1 period.

Usage::

    python benchmarks/delay_margin.py --out dm/ --model m_fast.npz --model-calibrated m_cal.npz
        [--seeds 1] [--max-extra 4] [--quick]

Writes ``dm/delay_margin.json`` and prints the table (margin, RMSE ratio at +1 per reference).
Without a model it identifies one (``flexmpc identify --samples 20000 --seed 0``, and
``--plant calibrated --lags 4`` for the calibrated twin).
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from flexmpc._io import write_json
from flexmpc.experiments.working_space import PLANTS
from flexmpc.ident import NarxConfig, NarxNet, identify_on_plant
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.plant.params import plant_variant
from flexmpc.sim.references import REFERENCE_NAMES
from flexmpc.tuning.delay_margin import MarginCriteria, delay_margin, registry_factory
from flexmpc.tuning.pid_tuner import pid_configs_for_loop

#: The margin every default controller must keep, periods.
REQUIRED_PERIODS = 1
#: The machines of ``--quick``: the nominal twins and the two highest-gain working-space machines.
QUICK = ("nominal", "calibrated", "flexure +20 %", "stiff + soft stamp")


def _model(path: Path | None, variant: str, out: Path) -> NarxNet:
    if path is not None:
        return NarxNet.load(path)
    lags = 4 if variant == "calibrated" else 2
    print(f"identifying the {variant} twin's model ...", file=sys.stderr, flush=True)
    model = identify_on_plant(FlexurePrinterTwin(plant_variant(variant), seed=0),
                              n_samples=20_000, seed=0,
                              config=NarxConfig(seed=0, n_y=lags, n_u=lags)).model
    model.save(out / f"model_{variant}.npz")
    return model


def machines(names: tuple[str, ...] | None = None) -> dict[str, tuple[PlantParams, str]]:
    """``{machine: (params, twin variant of its model)}``: the calibrated twin and the
    working-space machines (the nominal first), optionally only ``names``."""
    out: dict[str, tuple[PlantParams, str]] = {}
    for name, overrides in PLANTS.items():
        out[name] = (PlantParams.from_mapping(dict(overrides)), "fast")
        if name == "nominal":
            out["calibrated"] = (plant_variant("calibrated"), "calibrated")
    return out if names is None else {k: v for k, v in out.items() if k in names}


def _row(controller: str, machine: str, res: dict[str, Any]) -> str:
    plus1 = res["extra_delay"].get("+1", {}).get("references", {})
    ratios = " ".join(f"{plus1[r]['rmse_ratio']:8.2f}" if r in plus1 else f"{'-':>8}"
                      for r in REFERENCE_NAMES)
    step = plus1.get("step", {})
    settle = step.get("worst_settling_time_s")
    settle_txt = "-" if settle is None else "never" if settle != settle else f"{settle:.2f}"
    margin = f"{res['margin_periods']}{'+' if res['capped'] else ''}"
    ok = "yes" if res["margin_periods"] >= REQUIRED_PERIODS else "NO"
    return (f"{controller:<22} {machine:<22} {res['design_loop_delay_periods']:>2} {margin:>6} "
            f"{ratios} {settle_txt:>7} {ok:>4}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--model", type=Path, help="model of the fast twin (.npz)")
    ap.add_argument("--model-calibrated", type=Path, help="model of the calibrated twin (.npz)")
    ap.add_argument("--seeds", type=int, default=1, help="twin seeds per run (0, 1, ...)")
    ap.add_argument("--max-extra", type=int, default=4, help="cap of the extra delay, periods")
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--quick", action="store_true", help="the four machines of the requirement")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    models = {"fast": _model(args.model, "fast", args.out),
              "calibrated": _model(args.model_calibrated, "calibrated", args.out)}
    cells: list[tuple[str, str, Any, PlantParams]] = []
    for machine, (params, variant) in machines(QUICK if args.quick else None).items():
        cells.append(("adaptive", machine, registry_factory("adaptive", model=models[variant]),
                      params))
        # the gains ``run`` drives with on this loop (and so the fallback's)
        run_gains = pid_configs_for_loop(params.loop_delay_periods).get("pid")
        cells.append(("pid", machine, registry_factory("pid", config=run_gains), params))
        if run_gains is not None:
            cells.append(("pid (registry gains)", machine, registry_factory("pid"), params))
    seeds = tuple(range(args.seeds))
    criteria = MarginCriteria()
    per_cell = len(REFERENCE_NAMES) * len(seeds) * (args.max_extra + 1)

    # lazy: rich only for the progress display
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    results: dict[str, dict[str, Any]] = {}
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=Console(stderr=True)) as bar:
        task = bar.add_task("delay margin", total=len(cells) * per_cell)
        for controller, machine, make, params in cells:
            bar.update(task, description=f"{controller} on {machine}")
            res = delay_margin(make, params, seeds=seeds, max_extra_periods=args.max_extra,
                               duration_s=args.duration_s, criteria=criteria,
                               on_run=lambda *_: bar.advance(task))
            results.setdefault(controller, {})[machine] = res.to_dict()
    # the supervisor's fallback is run's pid: the same runs
    results["fallback"] = results["pid"]
    header = (f"{'controller':<22} {'machine':<22} {'d':>2} {'margin':>6} "
              + " ".join(f"{r + ' +1':>8}" for r in REFERENCE_NAMES) + f" {'settle':>7} {'ok':>4}")
    lines = [header]
    for controller, per_machine in results.items():
        for machine, res in per_machine.items():
            lines.append(_row(controller, machine, res))
    print("\n".join(lines))
    doc = {
        "kind": "flexmpc-delay-margin",
        "command": " ".join(shlex.quote(a) for a in ["python", "benchmarks/delay_margin.py",
                                                      *(argv if argv is not None
                                                        else sys.argv[1:])]),
        "required_margin_periods": REQUIRED_PERIODS,
        "criteria": {**dataclasses.asdict(criteria), "statement": criteria.describe()},
        "references": list(REFERENCE_NAMES),
        "seeds": list(seeds),
        "duration_s": args.duration_s,
        "fallback": "pid (the gains run gives it on each loop, the same runs)",
        "machines": {m: {"params": "calibrated variant" if m == "calibrated"
                         else dict(PLANTS.get(m, {}))}
                     for m in machines(QUICK if args.quick else None)},
        "margins": {c: {m: r["margin_periods"] for m, r in pm.items()}
                    for c, pm in results.items()},
        "results": results,
        "table": lines,
        "wall_s": time.perf_counter() - t0,
    }
    write_json(args.out / "delay_margin.json", doc)
    print(f"wall {doc['wall_s']:.0f} s -> {args.out / 'delay_margin.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
