"""The working-space benchmark: every set point on every machine, three controllers.

Set points 6-20 N with equal ends and 8 unequal pairs (splits up to 4 N), on the nominal twin
and nine machines that differ from the model (``flexmpc.experiments.working_space.PLANTS``),
``adaptive``, ``nnmpc`` and ``pid``, 3 seeds per cell, through the same sweep runner as
``flexmpc reproduce``; plus the windup case and the unequal staircase on a stiffer machine.
The runs use the controllers alone (no supervisor, so no tracking-loss fallback).

Usage::

    python benchmarks/working_space.py --out ws/ [--model m.npz] [--workers 2] [--quick]

Writes ``ws/working_space.json``, ``ws/working_space.png`` and ``ws/windup.png``, and prints a
summary per plant.  Without ``--model`` it identifies the default working-space model
(``flexmpc identify --samples 50000 --seed 0``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from flexmpc._io import write_json
from flexmpc.experiments.model_spec import ModelSpec
from flexmpc.experiments.sweep import SweepRunner
from flexmpc.experiments.working_space import WorkingSpaceConfig, assemble, tasks
from flexmpc.ident import NarxConfig, NarxNet, identify_on_plant
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.report.working_space import plot_windup, plot_working_space


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--model", type=Path)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="1 seed, 4 plants")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if args.model is not None:
        model = NarxNet.load(args.model)
    else:
        model = identify_on_plant(FlexurePrinterTwin(seed=0), n_samples=50_000, seed=0,
                                  config=NarxConfig(seed=0)).model
        model.save(args.out / "model.npz")
    config = WorkingSpaceConfig(seeds=args.seeds)
    if args.quick:
        keep = ("nominal", "flexure +20 %", "stamp -30 %", "stiff + soft stamp")
        config = WorkingSpaceConfig(seeds=1, plants={k: config.plants[k] for k in keep})
    todo = tasks(config, ModelSpec.from_model(model))

    def progress(label: str, done: int, total: int) -> None:
        if done % 50 == 0 or done == total:
            print(f"  {done}/{total} runs", file=sys.stderr, flush=True)

    with SweepRunner(workers=args.workers, progress=progress) as runner:
        outcomes = runner.run(todo, label="working_space")
    results = assemble(config, outcomes)
    results["wall_s"] = time.perf_counter() - t0
    write_json(args.out / "working_space.json", results)
    plot_working_space(results, args.out / "working_space.png")
    plot_windup(results, args.out / "windup.png")
    for name, p in results["plants"].items():
        cells = [f"{c}: sse {w['max_abs_steady_state_error_N']:.4f} rmse {w['max_rmse_N']:.4f}"
                 if w["max_abs_steady_state_error_N"] is not None else f"{c}: -"
                 for c, w in p["worst_reachable"].items()]
        n_unr = sum(1 for c in p["cells"] if c["reachable"] is False)
        print(f"{name:<24} worst reachable cell  " + " | ".join(cells)
              + (f"  ({n_unr} unreachable)" if n_unr else ""))
    for key, v in results["profiles"].items():
        if key.startswith("windup/"):
            print(f"{key}: 100 ms mean within {v['max_dev_after_1s_N']:.4f} N of 12 N from 1 s "
                  f"after the return; status while high {v['status_counts_high']}")
        else:
            print(f"{key}: largest step steady-state error {v['max_abs_step_error_N']:.4f} N")
    if results["errors"]:
        print(json.dumps(results["errors"], indent=1)[:2000], file=sys.stderr)
    print(f"wall {results['wall_s']:.0f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
