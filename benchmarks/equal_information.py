"""The comparison at equal information on the calibrated twin: ``adaptive`` against ``pid-2dof``,
``pid``, ``nnmpc`` and ``robust``, nominal and on mismatched machines of the working space,
every cell over paired twin seeds, judged by the paired rule.

Equal information: every controller is offered the same reference preview, ``--preview-steps``
samples (default the MPC's horizon, 7; ``pid`` reads the first, ``pid-2dof`` as far as the
loop's delay and lag make act, the MPCs all of them), and the same chain knowledge: the loop
delay of the model's file (the MPCs learned it; ``pid-2dof`` leads by it). One objective: the
PIDs carry the gains tuned to the measured RMSE under the true-force step overshoot bound and
the delay margin (``benchmarks/pid_baselines/gains_calibrated.json``, its constrained
searches); the MPCs their registry defaults. Every run settles 1 s on its first reference value
unrecorded, as Table IV's do (``sim.compare.DEFAULT_SETTLE_S``). Per cell: the measured-force RMSE, the true-force
RMSE, the true-force step overshoot (:func:`flexmpc.sim.metrics.step_overshoot_pct`) and the
line-width deviation (:func:`flexmpc.sim.metrics.line_width_deviation_um`), each the mean over
the two ends; verdicts :func:`flexmpc.sim.paired.paired_verdict` of ``adaptive`` against each
baseline.

Usage::

    python benchmarks/equal_information.py --model m.npz --out eq.json
        [--seeds 10 11 12 13 14] [--machines nominal "flexure +20 %" "stiff + soft stamp"]

The model: ``flexmpc identify --plant calibrated --samples 50000 --seed 0 --out m.npz`` (the
default lag order, the loop delay + 1 = 3). Prints the table (markdown) and writes the JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from flexmpc._io import write_json
from flexmpc.control.registry import make_controller
from flexmpc.experiments.line_width import line_width_curve
from flexmpc.experiments.working_space import PLANTS
from flexmpc.ident import NarxNet
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.params import plant_variant
from flexmpc.sim import simulate_closed_loop
from flexmpc.sim.compare import DEFAULT_SETTLE_S
from flexmpc.sim.metrics import (
    line_width_deviation_um,
    rmse_N,
    rmse_true_N,
    step_overshoot_pct,
)
from flexmpc.sim.paired import paired_verdict
from flexmpc.sim.references import make_reference

REFERENCES = ("step", "ramp", "sine")
CONTROLLERS = ("adaptive", "pid-2dof", "pid", "nnmpc", "robust")
MACHINES = ("nominal", "flexure +20 %", "stiff + soft stamp")
METRICS = ("rmse_N", "rmse_true_N", "overshoot_pct", "line_width_um")
GAINS = Path(__file__).resolve().parent / "pid_baselines" / "gains_calibrated.json"


def pid_gains(path: Path = GAINS) -> dict[str, dict]:
    """The constrained gains of each PID of a tuning run's file."""
    doc = json.loads(path.read_text())
    return {name: dict(entry["gains"]) for name, entry in doc["controllers"].items()}


def run_cell(model, controller: str, machine: str, reference: str, seed: int, *,
             gains: dict[str, dict], preview_steps: int, width) -> dict:
    """One closed loop on the calibrated twin changed as ``machine``: the four metrics (means
    over the ends; the overshoot ``None`` without steps) and the statuses seen."""
    params = dataclasses.replace(plant_variant("calibrated"), **PLANTS[machine])
    twin = FlexurePrinterTwin(params, seed=seed)
    opts = {"input_limits_V": twin.input_limits_V, "control_period_s": twin.control_period_s}
    config = gains.get(controller)
    if controller == "pid-2dof":
        config = {**config, "preview_steps": preview_steps}
    ctrl = make_controller(controller, model=model, config=config, **opts)
    ref = make_reference(reference)
    res = simulate_closed_loop(twin, ctrl, ref, ref.duration_s, seed=seed,
                               settle_s=DEFAULT_SETTLE_S)
    over = step_overshoot_pct(res.time_s, res.true_force_N, res.reference_N)
    width_dev = line_width_deviation_um(res.time_s, res.true_force_N, res.reference_N, width)
    return {"rmse_N": float(np.mean(rmse_N(res))),
            "rmse_true_N": float(np.mean(rmse_true_N(res))),
            "overshoot_pct": float(np.nanmean(over)) if np.any(np.isfinite(over)) else None,
            "line_width_um": float(np.mean(width_dev)),
            "statuses": sorted(set(map(str, res.status)))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[10, 11, 12, 13, 14])
    ap.add_argument("--machines", nargs="+", default=list(MACHINES), choices=list(PLANTS))
    ap.add_argument("--preview-steps", type=int, default=7)
    ap.add_argument("--gains", type=Path, default=GAINS)
    args = ap.parse_args(argv)
    model = NarxNet.load(args.model)
    gains = pid_gains(args.gains)
    width = line_width_curve()
    cells: dict = {}
    for machine in args.machines:
        for ctrl in CONTROLLERS:
            for ref in REFERENCES:
                cells.setdefault(machine, {}).setdefault(ctrl, {})[ref] = [
                    run_cell(model, ctrl, machine, ref, s, gains=gains,
                             preview_steps=args.preview_steps, width=width)
                    for s in args.seeds]
            print(f"{machine}: {ctrl} done", file=sys.stderr, flush=True)
    table = []
    for machine, by_ctrl in cells.items():
        for ctrl, by_ref in by_ctrl.items():
            for ref, runs in by_ref.items():
                row = {"machine": machine, "controller": ctrl, "reference": ref}
                for m in METRICS:
                    vals = [r[m] for r in runs]
                    if any(v is None for v in vals):
                        continue
                    row[m] = float(np.mean(vals))
                    row[f"{m}_spread"] = float(np.std(vals, ddof=1)) if len(vals) > 1 else None
                    if ctrl != "adaptive":
                        base = [r[m] for r in cells[machine]["adaptive"][ref]]
                        row[f"adaptive_vs_{m}"] = paired_verdict(base, vals)
                row["statuses"] = sorted({s for r in runs for s in r["statuses"]})
                table.append(row)
    write_json(args.out, {"model": str(args.model), "seeds": args.seeds,
                          "preview_steps": args.preview_steps, "gains": str(args.gains),
                          "table": table, "cells": cells})
    print(f"preview {args.preview_steps} samples for every controller; seeds {args.seeds}; "
          "adaptive's paired verdict against the row (measured RMSE; true-force RMSE)")
    print("| machine | controller | reference | measured RMSE (N) | true-force RMSE (N) | "
          "true-force step overshoot (%) | line width (µm) | adaptive vs it |")
    print("|---|---|---|---|---|---|---|---|")
    for r in table:
        over = f"{r['overshoot_pct']:.1f}" if "overshoot_pct" in r else ""
        v = "" if r["controller"] == "adaptive" else (
            f"{r['adaptive_vs_rmse_N']['verdict']}; {r['adaptive_vs_rmse_true_N']['verdict']}")
        print(f"| {r['machine']} | {r['controller']} | {r['reference']} | "
              f"{r['rmse_N']:.4f} ± {r['rmse_N_spread'] or 0:.4f} | "
              f"{r['rmse_true_N']:.4f} ± {r['rmse_true_N_spread'] or 0:.4f} | {over} | "
              f"{r['line_width_um']:.3f} | {v} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
