"""The true contact force in ``adaptive``'s cost: measured-force RMSE and true-force step
overshoot on the calibrated twin, the terms off against a small grid of weights, paired over
twin seeds.

The load cell reads the contact force through the calibrated twin's 20 ms filter; with
``true_force_weight`` and ``overshoot_weight`` the MPC also tracks, and bounds the overshoot
of, the force behind the filter (``docs/control.md``).  Every cell runs ``adaptive`` with the
registry's settings and only those two weights changed, on the step, ramp and sine references,
on twin seeds ``--seeds`` (noise and runout); the verdicts are
:func:`flexmpc.sim.paired.paired_verdict` of each setting against the terms off.

Usage::

    python benchmarks/true_force.py --model m.npz --out tf.json [--seeds 10 11 12 13 14]
        [--grid 0.3:0 0:30 0.3:30 ...]

The model: ``flexmpc identify --plant calibrated --lags 4 --samples 20000 --seed 0 --out
m.npz`` (its file records the twin's filter).  Prints the table and writes it as JSON.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from flexmpc._io import write_json
from flexmpc.control.registry import make_controller
from flexmpc.ident import NarxNet
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.params import plant_variant
from flexmpc.sim import simulate_closed_loop
from flexmpc.sim.metrics import rmse_N, rmse_true_N, step_overshoot_pct
from flexmpc.sim.paired import paired_verdict
from flexmpc.sim.references import make_reference

REFERENCES = ("step", "ramp", "sine")
#: (true_force_weight, overshoot_weight) pairs; (0, 0) is today's ``adaptive``.
GRID = ((0.0, 0.0), (0.3, 0.0), (1.0, 0.0), (0.0, 10.0), (0.0, 100.0), (0.3, 10.0),
        (0.3, 100.0))


def run_cell(model, reference: str, seed: int, w_f: float, rho: float) -> dict:
    """One closed loop: mean measured and true-force RMSE over the ends, N, and mean true-force
    step overshoot over the ends, % (``None`` without steps)."""
    twin = FlexurePrinterTwin(plant_variant("calibrated"), seed=seed)
    ctrl = make_controller("adaptive", model=model, input_limits_V=twin.input_limits_V,
                           control_period_s=twin.control_period_s,
                           config={"true_force_weight": w_f, "overshoot_weight": rho})
    ref = make_reference(reference)
    res = simulate_closed_loop(twin, ctrl, ref, ref.duration_s, seed=seed)
    over = step_overshoot_pct(res.time_s, res.true_force_N, res.reference_N)
    statuses = sorted(set(res.status))
    return {"rmse_N": float(np.mean(rmse_N(res))),
            "rmse_true_N": float(np.mean(rmse_true_N(res))),
            "overshoot_pct": float(np.nanmean(over)) if np.any(np.isfinite(over)) else None,
            "statuses": statuses,
            "true_force": ctrl.problem.true_force_on}


def _pair(text: str) -> tuple[float, float]:
    a, b = text.split(":")
    return float(a), float(b)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[10, 11, 12, 13, 14])
    ap.add_argument("--grid", type=_pair, nargs="+", default=None,
                    help="true_force_weight:overshoot_weight pairs (0:0 is always run)")
    args = ap.parse_args(argv)
    model = NarxNet.load(args.model)
    grid = [(0.0, 0.0)] + [g for g in (args.grid or GRID) if g != (0.0, 0.0)]
    cells: dict[str, dict] = {}
    for w_f, rho in grid:
        key = f"{w_f:g}:{rho:g}"
        cells[key] = {}
        for ref in REFERENCES:
            cells[key][ref] = [run_cell(model, ref, s, w_f, rho) for s in args.seeds]
        row = [f"{key:>9}"]
        for ref in REFERENCES:
            vals = cells[key][ref]
            row.append(f"{ref} {np.mean([v['rmse_N'] for v in vals]):.4f} N")
        step_over = [v["overshoot_pct"] for v in cells[key]["step"]]
        row.append(f"step overshoot {np.mean(step_over):.1f} %")
        print("  ".join(row), file=sys.stderr, flush=True)
    base = cells["0:0"]
    table = []
    for key, cell in cells.items():
        entry = {"setting": key, "seeds": args.seeds}
        for ref in REFERENCES:
            rm = [v["rmse_N"] for v in cell[ref]]
            entry[f"{ref}_rmse_N"] = float(np.mean(rm))
            entry[f"{ref}_rmse_true_N"] = float(np.mean([v["rmse_true_N"] for v in cell[ref]]))
            if key != "0:0":
                entry[f"{ref}_rmse_verdict"] = paired_verdict(rm, [v["rmse_N"] for v in base[ref]])
        ov = [v["overshoot_pct"] for v in cell["step"]]
        entry["step_overshoot_pct"] = float(np.mean(ov))
        entry["statuses"] = sorted({s for ref in REFERENCES for v in cell[ref]
                                    for s in v["statuses"]})
        if key != "0:0":
            entry["step_overshoot_verdict"] = paired_verdict(
                ov, [v["overshoot_pct"] for v in base["step"]])
        table.append(entry)
    write_json(args.out, {"model": str(args.model), "table": table, "cells": cells})
    print(f"{'setting':>9} {'step':>8} {'ramp':>8} {'sine':>8} {'overshoot':>10}  "
          f"{'true step/ramp/sine':>22}  verdicts (RMSE step/ramp/sine vs off; overshoot)")
    for e in table:
        v = "" if e["setting"] == "0:0" else " ".join(
            e[f"{r}_rmse_verdict"]["verdict"] for r in REFERENCES) + "; " + \
            e["step_overshoot_verdict"]["verdict"]
        print(f"{e['setting']:>9} {e['step_rmse_N']:8.4f} {e['ramp_rmse_N']:8.4f} "
              f"{e['sine_rmse_N']:8.4f} {e['step_overshoot_pct']:9.1f}%  "
              f"{e['step_rmse_true_N']:6.4f} {e['ramp_rmse_true_N']:6.4f} "
              f"{e['sine_rmse_true_N']:6.4f}  {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
