"""Table III: overshoot and rise time of a force step for the move weights lambda.

The proposed controller (``adaptive``, M = 2, P = 7) follows a step from
``config.table3_step_N[0]`` to ``[1]`` at both ends on the simulation twin; each level is held
``config.table3_hold_s``.  Overshoot is the peak above the new level as a percentage of the step;
rise time the time from 10 % to 90 % of the step (both from the measured force of each end, then
averaged over the two ends).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexmpc.experiments.base import Context, outcome_value, task_error
from flexmpc.experiments.common import (
    SIMULATION_PLANT,
    closed_loop,
    controller_available,
    mpc_settings,
    paper_values,
    unavailable,
)
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed

__all__ = ["KEY", "tasks", "assemble", "run", "step_response_metrics", "CONTROLLER"]

KEY = "table3"
CONTROLLER = "adaptive"


def _crossing_s(t: np.ndarray, frac: np.ndarray, level: float) -> float | None:
    """First time ``frac`` reaches ``level``, linearly interpolated between samples."""
    above = np.nonzero(frac >= level)[0]
    if above.size == 0:
        return None
    i = int(above[0])
    if i == 0:
        return float(t[0])
    f0, f1 = frac[i - 1], frac[i]
    return float(t[i - 1] + (level - f0) / (f1 - f0) * (t[i] - t[i - 1]))


def step_response_metrics(time_s: np.ndarray, y_N: np.ndarray, step_time_s: float,
                          before_N: np.ndarray | float, after_N: np.ndarray | float,
                          lead_s: float = 0.2) -> dict[str, Any]:
    """Overshoot (%) and 10-90 % rise time (ms) of each column of ``y_N`` after a step.

    Crossing times are interpolated linearly between samples.  The search starts ``lead_s``
    before the step, since an MPC that previews the reference starts to move before it.

    Parameters
    ----------
    time_s : ndarray, shape (n,)
    y_N : ndarray, shape (n, k)
        Responses, N.
    step_time_s : float
        When the reference steps, s.
    before_N, after_N : float or ndarray, shape (k,)
        Reference before and after the step, N.
    lead_s : float
        How long before the step the search starts, s.

    Returns
    -------
    dict
        ``overshoot_pct``, ``rise_time_ms`` (10 % to 90 %) and ``time_to_90_ms`` (from the
        reference step to 90 %; negative if reached before it), lists of k (None where 90 % is
        never reached).
    """
    t = np.asarray(time_s, dtype=float)
    y = np.asarray(y_N, dtype=float)
    k = int(np.searchsorted(t, step_time_s - lead_s))
    before = np.broadcast_to(np.asarray(before_N, dtype=float), (y.shape[1],))
    after = np.broadcast_to(np.asarray(after_N, dtype=float), (y.shape[1],))
    overshoot: list[float] = []
    rise: list[float | None] = []
    t90: list[float | None] = []
    for c in range(y.shape[1]):
        span = after[c] - before[c]
        if span == 0:
            raise ValueError("the step must change the reference")
        frac = (y[k:, c] - before[c]) / span
        overshoot.append(float(max(0.0, (np.max(frac) - 1.0) * 100.0)))
        a = _crossing_s(t[k:], frac, 0.1)
        b = _crossing_s(t[k:], frac, 0.9)
        rise.append(None if a is None or b is None else (b - a) * 1000.0)
        t90.append(None if b is None else (b - step_time_s) * 1000.0)
    return {"overshoot_pct": overshoot, "rise_time_ms": rise, "time_to_90_ms": t90}


def run_lambda(model: Any, lam: float, step_N: list[float], hold_s: float, seed: int
               ) -> dict[str, Any]:
    """One move weight (a task): the step run and its overshoot and rise time."""
    ref = {"kind": "step", "levels_N": list(step_N), "hold_s": hold_s}
    out = closed_loop(CONTROLLER, model, ref, seed=seed, plant=SIMULATION_PLANT,
                      settings=mpc_settings(lam=lam), trace_every_steps=1)
    if not out.get("finite", False):
        return out
    tr = out["trace"]
    metrics = step_response_metrics(np.array(tr["time_s"]), np.array(tr["y_N"]), hold_s,
                                    step_N[0], step_N[1])
    out.update(metrics)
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
              "hold_s": config.table3_hold_s, "seed": task_seed(config.seed, "table3")},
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
        "plant": SIMULATION_PLANT,
        "rows": rows,
        "paper": paper,
    }


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Table III on its own."""
    import sys

    from flexmpc.experiments.base import run_module

    return run_module(sys.modules[__name__], config, context, runner)
