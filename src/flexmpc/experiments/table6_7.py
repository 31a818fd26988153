"""Tables VI and VII: the controller's computation time over the M x P grid, and the share of a
step spent in the gradient, the prediction and the rest (M = 2, P = 7).

Measured here, on this machine's CPU (the paper's: an Intel Atom E3940 at 1.6 GHz in an NI
CompactRIO 9049), with the paper's 100 gradient iterations per step.  Each cell runs the
proposed controller with the paper's solver (``adaptive-gd``: gradient descent, every iteration
run) in closed loop on the default twin for
``config.timing_steps`` periods and reports the median step time (the first 5 steps, which
include compilation, are left out).

Table VII times the compiled kernels the step is made of, called from compiled loops (as the
solver calls them, without Python call overhead): one rollout of the network over the horizon
(the prediction, eq. 7) and one cost-and-gradient evaluation (a rollout plus the
backpropagation); a gradient-descent step makes ``N + 1`` of the latter.  So prediction
``= (N + 1) t_rollout``, gradient ``= (N + 1) (t_cost_grad - t_rollout)``, and the rest is the
step's median time less both (scaling, bias update, bookkeeping, Python call overhead).
"""

from __future__ import annotations

import functools
import sys
import time
from typing import Any

import numpy as np

from flexmpc.control import kernels as K
from flexmpc.experiments.base import Context, outcome_value, prepare, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import build_controller, controller_available, mpc_settings
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import make_plant
from flexmpc.experiments.records import unavailable
from flexmpc.experiments.sweep import SweepRunner, Task, TaskOutcome, task_seed
from flexmpc.sim import ConstantReference, simulate_closed_loop

__all__ = ["KEY", "KEY_TABLE7", "tasks", "assemble", "assemble_table7", "run", "run_table7",
           "ITERATIONS", "CONTROLLER"]

KEY = "table6"
KEY_TABLE7 = "table7"
#: The proposed method with the paper's solver, gradient descent (``adaptive`` itself may use
#: another solver); ``adaptive`` with ``solver = "gd"`` where the registry has no such entry.
CONTROLLER = "adaptive-gd"
FALLBACK_CONTROLLER = "adaptive"
#: Gradient iterations per step, as in the paper's timing appendix.
ITERATIONS = 100


def _timed_controller() -> tuple[str, dict[str, Any]]:
    """The controller timed and its fixed settings: gradient descent, every iteration run."""
    if controller_available(CONTROLLER):
        return CONTROLLER, {"solver": "gd", "tolerance": 0.0}
    return FALLBACK_CONTROLLER, {"solver": "gd", "tolerance": 0.0}


def time_cell(model: Any, M: int, P: int, steps: int, seed: int,
              plant: dict[str, Any] | None = None) -> dict[str, Any]:
    """Median step time of the controller with horizons (M, P) (a task)."""
    ref = {"kind": "constant", "level_N": 12.0, "duration_s": steps * 0.01}
    name, fixed = _timed_controller()
    out = closed_loop(name, model, ref, seed=seed, plant=plant,
                      settings={**mpc_settings(M=M, P=P, iterations=ITERATIONS), **fixed})
    return {"M": M, "P": P, "solve_time_us": out.get("solve_time_us"),
            "finite": out.get("finite")}


@functools.lru_cache(maxsize=1)
def _compiled_loops() -> tuple[Any, Any, Any]:
    """Compiled loops that call the kernels ``n`` times from native code, so that the timing
    holds no Python-to-numba call overhead (the solver calls them natively too)."""
    # lazy: compiles loops on first use only
    import numba as nb

    @nb.njit(cache=False)
    def loop_rollout(n, w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt,
                     ypred):
        for _ in range(n):
            K.rollout(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred)
        return ypred[0, 0]

    @nb.njit(cache=False)
    def loop_cost_grad(n, w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target,
                       weight, lam, u_prev, grad, x, hid, dlt, gy, ypred):
        c = 0.0
        for _ in range(n):
            c += K.cost_grad(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target,
                             weight, lam, u_prev, grad, x, hid, dlt, gy, ypred)
        return c

    @nb.njit(cache=False)
    def loop_solve(n, w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                   lam, u_prev, u_lo, u_hi, n_iter, eta, grad, x, hid, dlt, gy, ypred):
        c = 0.0
        for _ in range(n):
            cost, _it = K.solve_gd(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U,
                                   target, weight, lam, u_prev, u_lo, u_hi, n_iter, eta, 0.0,
                                   grad, x, hid, dlt, gy, ypred)
            c += cost
        return c

    return loop_rollout, loop_cost_grad, loop_solve


def _per_call_s(loop: Any, args: tuple, calls: int = 20_000, repeats: int = 5) -> float:
    """Median over ``repeats`` of the time per kernel call of ``loop(calls, *args)``, s."""
    loop(1, *args)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        loop(calls, *args)
        times.append((time.perf_counter() - t0) / calls)
    return float(np.median(times))


def routine_shares(model: Any, steps: int, seed: int, M: int = 2, P: int = 7,
                   plant: dict[str, Any] | None = None) -> dict[str, Any]:
    """Table VII (a task): shares of the step in gradient, prediction and the rest."""
    twin = make_plant(plant, seed=seed)
    name, fixed = _timed_controller()
    ctrl = build_controller(name, model,
                            {**mpc_settings(M=M, P=P, iterations=ITERATIONS), **fixed}, plant=twin)
    res = simulate_closed_loop(twin, ctrl,
                               ConstantReference(level_N=12.0, duration_s=steps * 0.01), seed=seed)
    w = ctrl.weights
    ws = K.Workspace(w.hidden, w.n_y, w.n_u, P, M)
    # the controller's own arrays at the end of the run where it exposes them (realistic
    # values: tanh costs depend on them a little), else neutral ones
    def state(name: str, default: np.ndarray) -> np.ndarray:
        v = getattr(ctrl, name, None)
        ok = isinstance(v, np.ndarray) and v.shape == default.shape
        return np.ascontiguousarray(v, dtype=float).copy() if ok else default

    y_hist = state("_y_hist", np.zeros((w.n_y, 2)))
    u_hist = state("_u_hist", np.zeros((w.n_u, 2)))
    u_fix = state("_u_fix", np.zeros((1, 2)))
    U = state("_U", np.full((M, 2), 0.1))
    target = state("_target", np.full((P, 2), 0.05))
    weight = np.ones((P, 2))
    u_prev = state("_u_prev", np.zeros(2))
    b2 = np.ascontiguousarray(ctrl.output_bias, dtype=float)
    loop_rollout, loop_cost_grad, loop_solve = _compiled_loops()
    n_iter = int(getattr(ctrl.config, "iterations", ITERATIONS))
    lo = np.ascontiguousarray(ctrl.problem.u_lo_s, dtype=float)
    hi = np.ascontiguousarray(ctrl.problem.u_hi_s, dtype=float)
    edge = ctrl.problem.edge
    roll_args = (w.w1, w.b1, w.w2, b2, y_hist, u_hist, u_fix, 0, edge, U, ws.x, ws.hid, ws.dlt,
                 ws.ypred)
    cg_args = (w.w1, w.b1, w.w2, b2, y_hist, u_hist, u_fix, 0, edge, U, target, weight, 0.1,
               u_prev, ws.grad, ws.x, ws.hid, ws.dlt, ws.gy, ws.ypred)
    solve_args = (w.w1, w.b1, w.w2, b2, y_hist, u_hist, u_fix, 0, edge, U, target, weight, 0.1,
                  u_prev, lo, hi, n_iter, float(ctrl.eta), ws.grad, ws.x, ws.hid, ws.dlt,
                  ws.gy, ws.ypred)
    y_last = res.y_N[-1].copy()
    r_future = np.full((ctrl.preview_steps, 2), 12.0)

    def step_loop(calls: int) -> None:
        for _ in range(calls):
            ctrl.step(y_last, r_future)

    # interleave the measurements so that a busy machine slows them all alike
    samples: dict[str, list[float]] = {"step": [], "roll": [], "cg": [], "solve": []}
    for _ in range(7):
        t0 = time.perf_counter()
        step_loop(200)
        samples["step"].append((time.perf_counter() - t0) / 200)
        samples["roll"].append(_per_call_s(loop_rollout, roll_args, repeats=1))
        samples["cg"].append(_per_call_s(loop_cost_grad, cg_args, repeats=1))
        samples["solve"].append(_per_call_s(loop_solve, solve_args, calls=200, repeats=1))
    t_step = float(np.median(samples["step"]))
    t_roll = float(np.median(samples["roll"]))
    t_cg = float(np.median(samples["cg"]))
    t_solve = float(np.median(samples["solve"]))
    share_pred = min(1.0, t_roll / t_cg)
    solve = min(t_solve, t_step)
    pred = solve * share_pred
    grad = solve - pred
    misc = max(t_step - solve, 0.0)
    total = pred + grad + misc
    n = n_iter + 1
    return {
        "M": M, "P": P, "iterations": n - 1,
        "step_median_us": t_step * 1e6,
        "closed_loop_step_median_us": float(np.median(res.solve_time_s[5:])) * 1e6,
        "rollout_us": t_roll * 1e6, "cost_grad_us": t_cg * 1e6, "solve_us": t_solve * 1e6,
        "percent": {"gradient": 100 * grad / total, "prediction": 100 * pred / total,
                    "misc": 100 * misc / total},
    }


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """One timing task per cell, and the Table VII breakdown."""
    if not controller_available(_timed_controller()[0]):
        return []
    seed = task_seed(config.seed, "table6")
    out = [Task(f"table6/M{M}_P{P}", time_cell,
                {"model": context.spec, "M": M, "P": P, "steps": config.timing_steps,
                 "seed": seed, "plant": config.plant()}, cost_s=0.01 * M * P + 0.5)
           for M, P in config.timing_cells]
    out.append(Task("table7", routine_shares,
                    {"model": context.spec, "steps": config.timing_steps, "seed": seed,
                     "plant": config.plant()},
                    cost_s=3.0))
    return out


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """Table VI: median step time (ms) per cell beside the paper's."""
    paper = paper_values()["table6"]
    name = _timed_controller()[0]
    if not controller_available(name):
        return {**unavailable(f"controller {name!r} is not registered"), "paper": paper}
    cells = []
    for M, P in config.timing_cells:
        key = f"table6/M{M}_P{P}"
        v = outcome_value(outcomes, key)
        row = paper["rows_from_P_equals_M_ms"].get(str(M), [])
        p_val = row[P - M] if 0 <= P - M < len(row) else None
        if v is None or v.get("solve_time_us") is None:
            cells.append({"M": M, "P": P, "status": "error", "paper_ms": p_val,
                          "reason": task_error(outcomes.get(key)) or "no timing"})
            continue
        st = v["solve_time_us"]
        cells.append({"M": M, "P": P, "median_ms": st["median"] / 1000.0,
                      "p99_ms": st["p99"] / 1000.0, "paper_ms": p_val})
    ratios = [c["paper_ms"] / c["median_ms"] for c in cells
              if c.get("median_ms") and c.get("paper_ms")]
    return {
        "caption": "Median controller step time (ms) over M x P, measured on this machine",
        "controller": name,
        "solver": "gd",
        "iterations": ITERATIONS,
        "M": list(config.timing_M),
        "P": list(config.timing_P),
        "steps_per_cell": config.timing_steps,
        "cells": cells,
        "paper_over_ours_median": float(np.median(ratios)) if ratios else None,
        "paper": paper,
    }


def assemble_table7(config: ReproduceConfig, context: Context,
                    outcomes: dict[str, TaskOutcome]) -> dict[str, Any]:
    """Table VII: the shares beside the paper's."""
    paper = paper_values()["table7"]
    name = _timed_controller()[0]
    if not controller_available(name):
        return {**unavailable(f"controller {name!r} is not registered"), "paper": paper}
    v = outcome_value(outcomes, "table7")
    if v is None:
        return {"status": "error", "reason": task_error(outcomes.get("table7")), "paper": paper}
    return {"caption": "Share of the controller step in its routines (M = 2, P = 7)",
            "controller": name, **v, "paper": paper}


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Table VI on its own."""
    return run_module(sys.modules[__name__], config, context, runner)


def run_table7(config: ReproduceConfig, context: Context | None = None, runner: Any = None
               ) -> dict[str, Any]:
    """Table VII on its own."""
    context = context or prepare(config)
    ts = [t for t in tasks(config, context) if t.key == "table7"]
    if runner is None:
        with SweepRunner(workers=1) as serial:
            outcomes = serial.run(ts, label=KEY_TABLE7)
    else:
        outcomes = runner.run(ts, label=KEY_TABLE7)
    return assemble_table7(config, context, outcomes)
