"""Table III: overshoot and rise time of a force step for the move weights lambda.

The proposed controller (``adaptive``, M = 2, P = 7, on the paper's cost (4): its delay
margin's settings undone, the move weight the row's) follows a step from
``config.table3_step_N[0]`` to ``[1]`` at both ends on the simulation twin; each level is held
``config.table3_hold_s``.  Overshoot, 10-90 % rise time and time to 90 % are those of
:mod:`flexmpc.sim.metrics` (crossings interpolated between samples) of the measured force of
each end, then averaged over the two ends.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import controller_available, mpc_settings
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import SIMULATION_PLANT
from flexmpc.experiments.records import unavailable
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed

__all__ = ["KEY", "tasks", "assemble", "run", "CONTROLLER"]

KEY = "table3"
CONTROLLER = "adaptive"


def run_lambda(model: Any, lam: float, step_N: list[float], hold_s: float, seed: int,
               plant: dict[str, Any] | None = None) -> dict[str, Any]:
    """One move weight (a task): the step run and its overshoot and rise time, on ``plant``
    (default: the simulation twin)."""
    plant = SIMULATION_PLANT if plant is None else plant
    ref = {"kind": "step", "levels_N": list(step_N), "hold_s": hold_s}
    out = closed_loop(CONTROLLER, model, ref, seed=seed, plant=plant,
                      settings=mpc_settings(lam=lam, paper_cost_of=CONTROLLER),
                      trace_every_steps=1)
    if not out.get("finite", False):
        return out
    tr = out["trace"]
    k0 = int(round((hold_s - 0.2) / 0.01))
    k1 = int(round((hold_s + min(hold_s, 1.0)) / 0.01))
    out["trace"] = {key: (v[k0:k1] if isinstance(v, list) else v) for key, v in tr.items()}
    return out


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """One task per lambda (the same seed for all)."""
    if not controller_available(CONTROLLER):
        return []
    return [
        Task(f"table3/lambda_{lam:g}", run_lambda,
             {"model": context.spec, "lam": float(lam), "step_N": list(config.table3_step_N),
              "hold_s": config.table3_hold_s, "seed": task_seed(config.seed, "table3"),
              "plant": config.plant(SIMULATION_PLANT)},
             cost_s=2.0 * config.table3_hold_s)
        for lam in config.lambdas
    ]


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """Rows of lambda, overshoot and rise time (mean of the two ends), beside the paper's."""
    paper = paper_values()["table3"]
    if not controller_available(CONTROLLER):
        return {**unavailable(f"controller {CONTROLLER!r} is not registered"), "paper": paper}
    rows = []
    for lam in config.lambdas:
        key = f"table3/lambda_{lam:g}"
        v = outcome_value(outcomes, key)
        p = next((r for r in paper["rows"] if abs(r["lambda"] - lam) < 1e-12), None)
        row: dict[str, Any] = {"lambda": float(lam),
                               "paper_overshoot_pct": None if p is None else p["overshoot_pct"],
                               "paper_rise_time_ms": None if p is None else p["rise_time_ms"]}
        if v is None or not v.get("finite", False):
            row.update({"status": "error" if v is None else "diverged",
                        "reason": task_error(outcomes.get(key)) if v is None else v.get("diverged")})
        else:
            rises = [r for r in v["rise_time_ms"] if r is not None]
            row.update({
                "overshoot_pct": float(np.mean(v["overshoot_pct"])),
                "overshoot_pct_per_end": v["overshoot_pct"],
                "rise_time_ms": float(np.mean(rises)) if len(rises) == 2 else None,
                "rise_time_ms_per_end": v["rise_time_ms"],
                "time_to_90_ms_per_end": v["time_to_90_ms"],
                "trace": v["trace"],
            })
        rows.append(row)
    return {
        "caption": "Overshoot and 10-90 % rise time of a step for the move weight lambda",
        "controller": CONTROLLER,
        "step_N": list(config.table3_step_N),
        "plant": config.plant(SIMULATION_PLANT),
        "rows": rows,
        "paper": paper,
    }


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Table III on its own."""
    return run_module(sys.modules[__name__], config, context, runner)
