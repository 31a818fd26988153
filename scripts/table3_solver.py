"""Table III's rise times against the optimiser's convergence (docs/twin.md).

On one plant variant and its identified model: the Table III step (12 -> 14 N, simulation twin)
for lambda = 0.01, 0.1, 1 with the paper's gradient descent (``adaptive-gd``, N = 100) at the
model's stable rate ``eta = 0.9 / L`` and at that rate divided by ``--divisors`` (a fixed step
too small to converge in 100 iterations), and with Gauss-Newton (``adaptive``).

    python scripts/table3_solver.py --model m_cal.npz --plant calibrated --out t3_solver.json \
        --divisors 1,10,30,100
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from flexmpc.control.registry import make_controller
from flexmpc.experiments.common import SIMULATION_PLANT, closed_loop, mpc_settings
from flexmpc.ident import NarxNet
from flexmpc.plant.params import plant_variant

STEP_N = (12.0, 14.0)
HOLD_S = 2.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--plant", default="fast")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--divisors", default="1,10,100",
                    help="comma-separated: eta = (0.9 / L) / divisor")
    args = ap.parse_args()
    divisors = [float(v) for v in args.divisors.split(",")]
    model = NarxNet.load(args.model)
    plant = {**plant_variant(args.plant).to_dict(), **SIMULATION_PLANT}
    ref = {"kind": "step", "levels_N": list(STEP_N), "hold_s": HOLD_S}
    rows = []
    for lam in (0.01, 0.1, 1.0):
        eta = make_controller("adaptive-gd", model=model,
                              config=mpc_settings(lam=lam)).eta
        cases = [("adaptive", {}, "Gauss-Newton")]
        for div in divisors:
            cases.append(("adaptive-gd", {"learning_rate": eta / div},
                          f"gradient descent, eta = {eta / div:.3g} (0.9/L / {div:g})"))
        row = {"lambda": lam}
        for name, extra, label in cases:
            r = closed_loop(name, model, ref, seed=0, plant=plant,
                            settings={**mpc_settings(lam=lam), **extra})
            rises = [v for v in r["rise_time_ms"] if v is not None]
            row[label] = {"rise_time_ms": float(np.mean(rises)) if len(rises) == 2 else None,
                          "overshoot_pct": float(np.mean(r["overshoot_pct"])),
                          "true_overshoot_pct": float(np.mean(r["overshoot_true_force_pct"]))}
            print(f"lambda {lam:g} {label}: {row[label]}", flush=True)
        rows.append(row)
    args.out.write_text(json.dumps({"plant": args.plant, "model": str(args.model),
                                    "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
