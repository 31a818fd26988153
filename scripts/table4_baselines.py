"""Table IV against the tuned baselines, with the true contact force's overshoot on steps.

For one model and plant (a variant name or TOML, optionally with the Fig. 8 mismatch
``flexure_stiffness_N_per_mm = 12``, ``stamp_modulus_MPa = 1.2`` on top): every controller of
``--controllers`` on step, ramp and sine (``flexmpc.sim.compare.compare_controllers``, seed 0,
1 s settling), and ``adaptive`` with its reference preview held at r(k+1) over the horizon
(``adaptive/held-preview``: how much the MPC's preview of the reference is worth). Writes JSON
and prints a Markdown table: mean RMSE of the measured force per reference, and on the step
reference the overshoot of the measured force and of the true contact force (mean of the two
ends).

    python scripts/table4_baselines.py --model m0.npz --plant fast --out t4_fast.json
    python scripts/table4_baselines.py --model m_cal.npz --plant calibrated --mismatch \
        --pid-gains gains_cal.json --out t4_cal_mm.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from flexmpc.cli._common import load_plant_params
from flexmpc.control.registry import make_controller
from flexmpc.ident import NarxNet
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import make_reference, simulate_closed_loop
from flexmpc.sim.compare import compare_controllers
from flexmpc.sim.metrics import summary
from flexmpc.tuning.pid_tuner import gains_configs, load_gains

MISMATCH = {"flexure_stiffness_N_per_mm": 12.0, "stamp_modulus_MPa": 1.2}
REFS = ("step", "ramp", "sine")


class HeldPreview:
    """A controller seeing only r(k+1), held over its whole horizon."""

    def __init__(self, inner):
        self.inner = inner
        self.preview_steps = inner.preview_steps
        self.name = inner.name + "/held-preview"

    @property
    def last_info(self):
        return self.inner.last_info

    def reset(self, y_past, u_past):
        self.inner.reset(y_past, u_past)

    def step(self, y, r):
        return self.inner.step(y, np.tile(r[0], (r.shape[0], 1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--plant", default="fast")
    ap.add_argument("--mismatch", action="store_true")
    ap.add_argument("--pid-gains", type=Path)
    ap.add_argument("--controllers", default="pid,pid-ff,nnmpc,robust,adaptive,adaptive-gd")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    params = load_plant_params(args.plant)
    if args.mismatch:
        params = dataclasses.replace(params, **MISMATCH)
    model = NarxNet.load(args.model)
    configs = gains_configs(load_gains(args.pid_gains)) if args.pid_gains else None
    names = tuple(args.controllers.split(","))
    comp = compare_controllers(model, params=params, controllers=names, configs=configs)
    details = dict(comp.details)
    held = {}
    for ref in REFS:
        twin = FlexurePrinterTwin(params, seed=0)
        ctrl = HeldPreview(make_controller("adaptive", model=model,
                                           input_limits_V=twin.input_limits_V,
                                           control_period_s=twin.control_period_s))
        held[ref] = summary(simulate_closed_loop(twin, ctrl, make_reference(ref), seed=0,
                                                 settle_s=1.0))
    details["adaptive/held-preview"] = held
    rows = ["| controller | step | ramp | sine | step overshoot, measured | step overshoot, true force |",
            "|---|---|---|---|---|---|"]
    for name, per in details.items():
        cells = [f"{per[r]['rmse_mean_N']:.4f}" for r in REFS]
        os_m = np.nanmean([v for v in per["step"]["overshoot_pct"] if v is not None])
        os_t = np.nanmean([v for v in per["step"].get("overshoot_true_force_pct", [None])
                           if v is not None])
        rows.append(f"| {name} | " + " | ".join(cells) + f" | {os_m:.1f} % | {os_t:.1f} % |")
    table = "\n".join(rows)
    print(table)
    args.out.write_text(json.dumps({"plant": args.plant, "mismatch": args.mismatch,
                                    "pid_gains": str(args.pid_gains), "model": str(args.model),
                                    "details": details, "markdown": table}, indent=1))


if __name__ == "__main__":
    main()
