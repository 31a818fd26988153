"""The PID baselines at one objective (docs/control.md, "PID baselines at one objective"):
measured RMSE per reference and the true contact force's step overshoot of ``pid``, ``pid-ff``
and ``pid-2dof``, each tuned under the requirements and without them, over held-out twin seeds;
prints a Markdown table (mean +- standard deviation over the seeds) and, with ``--json``,
writes the figures.

Usage::

    python benchmarks/pid_baselines.py --gains fast=gains_fast.json \\
        --gains calibrated=gains_calibrated.json [--seeds 10,11,12,13,14] [--json out.json]

Each gains file is a ``flexmpc tune-pid`` run on that twin (its ``gains`` are the tuning under
the requirements, its ``unconstrained`` entry the tuning without them).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from flexmpc.control.pid import PIDConfig, PIDController
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.spec import resolve_plant
from flexmpc.sim import make_reference, simulate_closed_loop
from flexmpc.sim.metrics import rmse_N, step_response_metrics
from flexmpc.tuning.pid_tuner import TUNED_CONTROLLERS, load_gains

REFERENCES = ("step", "ramp", "sine")


def measure(variant: str, gains: dict, seeds: tuple[int, ...]) -> dict:
    """``{reference: [rmse_mean_N per seed]}`` and ``overshoot_pct`` (the worse end, per seed)."""
    params = resolve_plant(variant)
    cfg = PIDConfig.from_mapping(gains)
    out: dict = {ref: [] for ref in REFERENCES}
    out["overshoot_pct"] = []
    for ref in REFERENCES:
        for seed in seeds:
            res = simulate_closed_loop(FlexurePrinterTwin(params, seed=seed), PIDController(cfg),
                                       make_reference(ref), 10.0, seed=seed, settle_s=1.0)
            out[ref].append(float(np.mean(rmse_N(res))))
            if ref == "step":
                out["overshoot_pct"].append(
                    float(np.max(step_response_metrics(res, true_force=True)[0])))
    return out


def _cell(values: list[float], fmt: str) -> str:
    return f"{np.mean(values):{fmt}} ± {np.std(values, ddof=1):{fmt}}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gains", action="append", required=True,
                    help="VARIANT=PATH of a tune-pid gains file (repeatable)")
    ap.add_argument("--seeds", default="10,11,12,13,14")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    seeds = tuple(int(s) for s in args.seeds.split(","))
    rows, figures = [], {}
    for item in args.gains:
        variant, _, path = item.partition("=")
        doc = load_gains(path)
        for name in TUNED_CONTROLLERS:
            entry = doc["controllers"].get(name)
            if entry is None:
                continue
            tunings = [("constrained", entry["gains"])]
            if "unconstrained" in entry and entry["unconstrained"]["gains"] != entry["gains"]:
                tunings.append(("unconstrained", entry["unconstrained"]["gains"]))
            elif "unconstrained" in entry:
                tunings.append(("unconstrained (= constrained)", entry["gains"]))
            for label, gains in tunings:
                m = measure(variant, gains, seeds)
                figures[f"{variant}/{name}/{label}"] = m
                rows.append(f"| {variant} | {name} | {label} | "
                            + " | ".join(_cell(m[r], ".4f") for r in REFERENCES)
                            + f" | {_cell(m['overshoot_pct'], '.1f')} |")
    print(f"Twin seeds {', '.join(map(str, seeds))}; mean ± standard deviation over the seeds.\n")
    print("| twin | controller | tuning | step RMSE (N) | ramp RMSE (N) | sine RMSE (N) "
          "| true-force step overshoot (%) |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"seeds": seeds, "figures": figures}, f, indent=1)


if __name__ == "__main__":
    main()
