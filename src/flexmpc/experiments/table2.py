"""Table II: mean RMSE over the step, ramp and sine references for every (M, P), M <= P.

The proposed controller (``config.grid_controller``, ``adaptive``, on the paper's cost (4) with
lambda = 0.1: its delay margin's settings undone) runs with control horizon M and prediction
horizon P on the simulation twin (no disturbances, as the paper's tuning runs
were simulations).  A cell is marked unstable by :func:`instability_reasons`.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import controller_available, mpc_settings
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import SIMULATION_PLANT, twin_caption
from flexmpc.experiments.records import unavailable
from flexmpc.experiments.reference_specs import reference_specs
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed

__all__ = ["KEY", "tasks", "assemble", "run", "instability_reasons", "CRITERION"]

KEY = "table2"

#: Last window of a run looked at by the criterion, s.
LATE_S = 1.0
#: Standard deviation of the tracking error over the last LATE_S above which the loop has not
#: come to rest, N (a constant offset is a steady-state error, not instability).
LATE_STD_LIMIT_N = 0.25
#: Sum of |du| per end over the last LATE_S above which the command oscillates, V.
INPUT_TRAVEL_LIMIT_V = 5.0
#: Share of samples with a command at an amplifier limit above which the loop has run away.
SATURATION_LIMIT = 0.5
#: Mean tracking error over the last LATE_S above which the loop has lost the reference, N.
LOST_LIMIT_N = 3.0

CRITERION = (
    "A cell is unstable if, for any of the three references, the run (a) produced a non-finite "
    "command or force, or drove a flexure into its stroke limit; or (b) over the last "
    f"{LATE_S:g} s the standard deviation of its tracking error exceeds {LATE_STD_LIMIT_N:g} N "
    "(the loop has not come to rest; a constant offset counts as steady-state error, not as "
    f"instability); or (c) over the last {LATE_S:g} s the command travels more than "
    f"{INPUT_TRAVEL_LIMIT_V:g} V at either end (sum of |du|: a limit cycle, not a converged "
    f"loop); or (d) more than {SATURATION_LIMIT:.0%} of the commands sit at an amplifier "
    f"limit; or (e) over the last {LATE_S:g} s its mean tracking error exceeds "
    f"{LOST_LIMIT_N:g} N at either end (the loop came to rest far from the reference: it has "
    "lost it)."
)


def instability_reasons(run: dict[str, Any] | None) -> list[str]:
    """The parts of :data:`CRITERION` a closed-loop summary violates (empty: stable)."""
    if run is None:
        return ["run failed"]
    reasons = []
    if not run.get("finite", False):
        reasons.append("non-finite" + (f" ({run['diverged']})" if run.get("diverged") else ""))
        return reasons
    if "stroke_limit" in run.get("faults", []):
        reasons.append("stroke limit")
    late_std = [math.sqrt(max(r * r - m * m, 0.0))
                for r, m in zip(run["late_rms_error_N"], run["steady_state_error_N"], strict=True)]
    if max(late_std) > LATE_STD_LIMIT_N:
        reasons.append(f"late error std {max(late_std):.2f} N")
    if max(run["late_input_travel_V"]) > INPUT_TRAVEL_LIMIT_V:
        reasons.append(f"input travel {max(run['late_input_travel_V']):.1f} V")
    if run["saturated_fraction"] > SATURATION_LIMIT:
        reasons.append(f"saturated {run['saturated_fraction']:.0%}")
    lost = max(abs(m) for m in run["steady_state_error_N"])
    if lost > LOST_LIMIT_N:
        reasons.append(f"lost the reference (mean error {lost:.1f} N)")
    return reasons


def run_cell(controller: str, model: Any, M: int, P: int, reference: dict[str, Any], seed: int,
             plant: dict[str, Any] | None = None) -> dict[str, Any]:
    """One (M, P) cell on one reference (a task), on ``plant`` (default: the simulation twin)."""
    plant = SIMULATION_PLANT if plant is None else plant
    out = closed_loop(controller, model, reference, seed=seed, plant=plant,
                      settings=mpc_settings(M=M, P=P, paper_cost_of=controller),
                      late_s=LATE_S)
    out.pop("trace", None)
    return out


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """One task per cell and reference; the seed depends on the reference only (common random
    numbers across cells)."""
    if not controller_available(config.grid_controller):
        return []
    refs = reference_specs(config)
    out = []
    for M, P in config.grid_cells:
        for name, spec in refs.items():
            out.append(Task(
                f"table2/M{M}_P{P}/{name}", run_cell,
                {"controller": config.grid_controller, "model": context.spec, "M": M, "P": P,
                 "reference": spec, "seed": task_seed(config.seed, f"table2/{name}"),
                 "plant": config.plant(SIMULATION_PLANT)},
                cost_s=0.05 * M * P + 1.0,
            ))
    return out


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """The grid of mean RMSEs with the unstable cells marked, beside the paper's."""
    paper = paper_values()["table2"]
    if not controller_available(config.grid_controller):
        return {**unavailable(f"controller {config.grid_controller!r} is not registered"),
                "paper": paper, "criterion": CRITERION}
    refs = list(reference_specs(config))
    cells = []
    for M, P in config.grid_cells:
        per_ref: dict[str, Any] = {}
        reasons: list[str] = []
        errors: list[str] = []
        for name in refs:
            key = f"table2/M{M}_P{P}/{name}"
            v = outcome_value(outcomes, key)
            if v is None:
                errors.append(f"{name}: {task_error(outcomes.get(key))}")
                per_ref[name] = None
                continue
            per_ref[name] = v["rmse_mean_N"]
            reasons += [f"{name}: {r}" for r in instability_reasons(v)]
        vals = [x for x in per_ref.values() if x is not None]
        mean = float(np.mean(vals)) if len(vals) == len(refs) else None
        p_row = paper["rows_from_P_equals_M_rmse_N"].get(str(M))
        p_val = None
        if p_row is not None and 0 <= P - M < len(p_row):
            p_val = p_row[P - M]
        cells.append({
            "M": M, "P": P, "mean_rmse_N": mean, "rmse_N_by_reference": per_ref,
            "stable": not reasons and not errors, "reasons": reasons, "errors": errors,
            "paper_mean_rmse_N": p_val, "paper_stable": p_row is not None and p_val is not None,
        })
    stable = [c for c in cells if c["stable"] and c["mean_rmse_N"] is not None]
    best = min(stable, key=lambda c: c["mean_rmse_N"]) if stable else None
    chosen = next((c for c in cells if c["M"] == 2 and c["P"] == 7), None)
    return {
        "caption": twin_caption("Mean RMSE (N) over step, ramp and sine for M x P",
                                config.plant_variant, simulation=True),
        "controller": config.grid_controller,
        "plant": config.plant(SIMULATION_PLANT),
        "M": list(config.grid_M),
        "P": list(config.grid_P),
        "cells": cells,
        "criterion": CRITERION,
        "n_unstable": sum(not c["stable"] for c in cells),
        "best": None if best is None else {"M": best["M"], "P": best["P"],
                                           "mean_rmse_N": best["mean_rmse_N"]},
        "paper_choice": {"M": 2, "P": 7,
                         "mean_rmse_N": None if chosen is None else chosen["mean_rmse_N"]},
        "paper": paper,
    }


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Table II on its own."""
    return run_module(sys.modules[__name__], config, context, runner)
