"""The working space: does a controller hold every set point, on machines off the model?

A matrix of cells -- set points (equal ends from 6 to 20 N and unequal pairs with splits up to
4 N) by plants (the nominal twin and machines that differ from the model) by controllers by
seeds -- each one closed-loop run from the plant's initial equilibrium, summarised by its settled
RMSE and steady-state error of the measured force and of the true contact force.  Each plant's
own static sweep (:func:`flexmpc.ident.region.find_command_region`) says which set points it can
reach with a 10 % actuator margin; an unreachable cell must show ``saturated`` and no windup,
not zero error.  Two more cases: the windup recovery (20 s at an unreachable set point, then
back to 12 N) and a staircase of unequal set points on a stiffer machine with a softer stamp.

The runs go through the same sweep runner as ``flexmpc reproduce``
(:class:`~flexmpc.experiments.sweep.SweepRunner`, serial or Dask); ``benchmarks/working_space.py``
drives the full matrix and writes the JSON and the heat map.
"""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexmpc.experiments.controllers import build_controller
from flexmpc.experiments.model_spec import resolve_model
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed
from flexmpc.ident.region import find_command_region
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.sim import metrics, simulate_closed_loop
from flexmpc.sim.references import ConstantReference, ProfileReference

__all__ = [
    "EQUAL_SET_POINTS_N",
    "UNEQUAL_SET_POINTS_N",
    "PLANTS",
    "STAIRCASE_N",
    "WorkingSpaceConfig",
    "reachable_set_points",
    "run_cell",
    "run_profile",
    "tasks",
    "assemble",
    "moving_mean",
]

#: Equal set points at both ends, N.
EQUAL_SET_POINTS_N: tuple[tuple[float, float], ...] = tuple((f, f) for f in range(6, 21, 2))
#: Unequal set points (inner, outer), N: splits of 1 to 4 N both ways across the range.
UNEQUAL_SET_POINTS_N: tuple[tuple[float, float], ...] = (
    (6.0, 10.0), (10.0, 6.0), (10.0, 15.0), (15.0, 11.0), (12.0, 14.0), (14.0, 11.5),
    (16.0, 20.0), (20.0, 17.0),
)

#: The machines of the matrix: name -> ``PlantParams`` keys changed from the nominal twin.
PLANTS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "flexure -20 %": {"flexure_stiffness_N_per_mm": 8.0},
    "flexure +20 %": {"flexure_stiffness_N_per_mm": 12.0},
    "stamp -30 %": {"stamp_modulus_MPa": 1.05},
    "stamp +30 %": {"stamp_modulus_MPa": 1.95},
    "stiff + soft stamp": {"flexure_stiffness_N_per_mm": 12.0, "stamp_modulus_MPa": 1.2},
    "misalignment +-0.1 mm": {"misalignment_mm": (1.4514, -0.9159)},
    "runout x3": {"runout_um": 30.0},
    "web 10 mm/s": {"web_speed_mm_per_s": 10.0},
    "tension +50 %": {"web_tension_N": 30.0},
}

#: The staircase of set points (inner, outer), N, each held ``STAIRCASE_HOLD_S``.
STAIRCASE_N: tuple[tuple[float, float], ...] = (
    (12.0, 12.0), (14.0, 11.5), (11.0, 14.5), (13.0, 13.0), (14.0, 13.5),
)
STAIRCASE_HOLD_S = 6.0
#: The windup case: this long at an unreachable set point, then this long back at 12 N.
WINDUP_HIGH_N = (40.0, 40.0)
WINDUP_HIGH_S = 20.0
WINDUP_BACK_S = 6.0
WINDUP_LEVEL_N = 12.0


@dataclass(frozen=True)
class WorkingSpaceConfig:
    """Size of the matrix.

    Attributes
    ----------
    set_points_N : tuple of (inner, outer)
    plants : dict
        Name -> plant overrides.
    controllers : tuple of str
    seeds : int
        Runs per cell (plant seeds derived from the base seed and the cell's key).
    duration_s : float
        Length of each run, s.
    settle_s : float
        Start of the settled window (RMSE), s.
    window_s : float
        Final window of the steady-state error, s.
    seed : int
        Base seed.
    actuator_margin : float
        Share of the amplifier's range a reachable set point leaves in reserve.
    """
    set_points_N: tuple[tuple[float, float], ...] = EQUAL_SET_POINTS_N + UNEQUAL_SET_POINTS_N
    plants: dict[str, dict[str, Any]] = field(default_factory=lambda: dict(PLANTS))
    controllers: tuple[str, ...] = ("adaptive", "nnmpc", "pid")
    seeds: int = 3
    duration_s: float = 8.0
    settle_s: float = 4.0
    window_s: float = 2.0
    seed: int = 0
    actuator_margin: float = 0.10


def _plant(overrides: dict[str, Any], seed: int) -> Any:
    return FlexurePrinterTwin(PlantParams.from_mapping(dict(overrides)), seed=seed)


def reachable_set_points(overrides: dict[str, Any], set_points_N, *,
                         actuator_margin: float = 0.10, seed: int = 0) -> list[bool]:
    """Whether each set point's static command on this plant lies within its amplifier's range
    shrunk by ``actuator_margin`` (from the plant's own static sweep)."""
    twin = _plant(overrides, seed)
    pts = np.asarray(set_points_N, dtype=float)
    lo, hi = float(pts.min()), float(pts.max())
    split = float(np.max(np.abs(pts[:, 0] - pts[:, 1])))
    region = find_command_region(twin, (lo, hi), split, seed=seed)
    smap = region.static_map
    lim = np.asarray(twin.input_limits_V, dtype=float)
    span = lim[:, 1] - lim[:, 0]
    inner_lo, inner_hi = lim[:, 0] + actuator_margin * span, lim[:, 1] - actuator_margin * span
    centre = region.box_V.mean(axis=1)
    out = []
    for p in pts:
        u = smap.inverse_V(p, centre)
        out.append(bool(np.all(np.isfinite(u)) and np.all(u >= inner_lo) and np.all(u <= inner_hi)))
    return out


def moving_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Trailing moving mean over ``n`` samples along axis 0 (the first ``n - 1`` rows: nan)."""
    x = np.asarray(x, dtype=float)
    c = np.cumsum(np.vstack([np.zeros((1,) + x.shape[1:]), x]), axis=0)
    out = np.full_like(x, np.nan)
    out[n - 1:] = (c[n:] - c[:-n]) / n
    return out


def _summary(res: Any, settle_s: float, window_s: float) -> dict[str, Any]:
    sse = metrics.steady_state_error_N(res, window_s)
    t_end = res.time_s[-1]
    w = res.time_s >= t_end - window_s + 1e-9
    true_sse = (np.full(2, np.nan) if res.true_force_N is None
                else np.mean(res.reference_N[w] - res.true_force_N[w], axis=0))
    return {
        "rmse_N": metrics.rmse_N(res, settle_s).tolist(),
        "steady_state_error_N": sse.tolist(),
        "true_force_rmse_N": metrics.rmse_true_N(res, settle_s).tolist(),
        "true_force_steady_state_error_N": true_sse.tolist(),
        "status_counts": dict(Counter(i.status for i in res.info)),
        "final_command_V": res.u_V[-1].tolist(),
    }


def run_cell(controller: str, model: Any, set_point_N: tuple[float, float], plant: dict,
             *, seed: int, duration_s: float = 8.0, settle_s: float = 4.0,
             window_s: float = 2.0) -> dict[str, Any]:
    """One cell: hold ``set_point_N`` from the plant's initial equilibrium.

    Returns
    -------
    dict
        ``rmse_N`` (settled, from ``settle_s``), ``steady_state_error_N`` (mean over the last
        ``window_s``), the same of the true contact force, ``status_counts``, the final command.
    """
    twin = _plant(plant, seed)
    ctrl = build_controller(controller, resolve_model(model), None, plant=twin)
    ref = ConstantReference(level_N=tuple(float(v) for v in set_point_N), duration_s=duration_s)
    res = simulate_closed_loop(twin, ctrl, ref, duration_s, seed=seed)
    out = _summary(res, settle_s, window_s)
    out["faults"] = list(twin.faults)
    return out


def run_profile(controller: str, model: Any, kind: str, plant: dict | None = None, *,
                seed: int = 0) -> dict[str, Any]:
    """The windup case (``kind = "windup"``) or the staircase (``"staircase"``).

    Returns
    -------
    dict
        Windup: ``max_dev_after_1s_N`` (largest deviation of the 100 ms moving mean of the
        measured force from 12 N, from 1 s after the return on), ``status_counts_high`` (while at
        the unreachable set point), ``max_abs_command_V``, ``trace`` (decimated).  Staircase: per
        step the steady-state error over its last 2 s, and ``max_abs_step_error_N``.
    """
    twin = _plant(plant or {}, seed)
    ctrl = build_controller(controller, resolve_model(model), None, plant=twin)
    dt = float(twin.control_period_s)
    if kind == "windup":
        t = np.array([0.0, WINDUP_HIGH_S - dt, WINDUP_HIGH_S, WINDUP_HIGH_S + WINDUP_BACK_S])
        v = np.array([WINDUP_HIGH_N, WINDUP_HIGH_N, (WINDUP_LEVEL_N,) * 2, (WINDUP_LEVEL_N,) * 2])
    elif kind == "staircase":
        t = np.repeat(np.arange(len(STAIRCASE_N)) * STAIRCASE_HOLD_S, 2)
        t[1::2] += STAIRCASE_HOLD_S - dt
        v = np.repeat(np.array(STAIRCASE_N), 2, axis=0)
    else:
        raise ValueError(f"kind must be 'windup' or 'staircase', got {kind!r}")
    ref = ProfileReference(t, v)
    res = simulate_closed_loop(twin, ctrl, ref, float(t[-1]), seed=seed)
    status = [i.status for i in res.info]
    if kind == "windup":
        mm = moving_mean(res.y_N, int(round(0.1 / dt)))
        after = res.time_s >= WINDUP_HIGH_S + 1.0
        high = res.time_s < WINDUP_HIGH_S
        k = slice(None, None, 5)
        return {
            "max_dev_after_1s_N": float(np.nanmax(np.abs(mm[after] - WINDUP_LEVEL_N))),
            "status_counts_high": dict(Counter(s for s, h in zip(status, high, strict=True) if h)),
            "status_counts_back": dict(Counter(s for s, h in zip(status, high, strict=True)
                                               if not h)),
            "max_abs_command_V": float(np.max(np.abs(res.u_V))),
            "trace": {"time_s": res.time_s[k].round(3).tolist(),
                      "y_N": res.y_N[k].round(4).tolist(),
                      "moving_mean_N": np.nan_to_num(mm[k]).round(4).tolist(),
                      "u_V": res.u_V[k].round(4).tolist()},
        }
    steps = []
    for i, sp in enumerate(STAIRCASE_N):
        t1 = (i + 1) * STAIRCASE_HOLD_S
        w = (res.time_s >= t1 - 2.0) & (res.time_s < t1 - dt / 2)
        e = np.mean(res.reference_N[w] - res.y_N[w], axis=0)
        steps.append({"set_point_N": list(sp), "steady_state_error_N": e.tolist()})
    return {
        "steps": steps,
        "max_abs_step_error_N": float(max(np.max(np.abs(s["steady_state_error_N"]))
                                          for s in steps)),
        "status_counts": dict(Counter(status)),
    }


def _key(plant: str, sp: tuple[float, float], ctrl: str, s: int) -> str:
    return f"working_space/{plant}/{sp[0]:g}-{sp[1]:g}/{ctrl}/seed{s}"


def tasks(config: WorkingSpaceConfig, model: Any, *, profiles: bool = True) -> list[Task]:
    """The matrix's runs (a cell's seeds shared by its controllers), the reachability of each
    plant, and the windup and staircase cases."""
    out = []
    for name, overrides in config.plants.items():
        out.append(Task(f"working_space/{name}/reachable", reachable_set_points,
                        {"overrides": overrides, "set_points_N": config.set_points_N,
                         "actuator_margin": config.actuator_margin, "seed": config.seed},
                        cost_s=1.0))
        for sp, s in itertools.product(config.set_points_N, range(config.seeds)):
            seed = task_seed(config.seed, f"working_space/{name}/{sp}/{s}")
            for ctrl in config.controllers:
                out.append(Task(_key(name, sp, ctrl, s), run_cell,
                                {"controller": ctrl, "model": model, "set_point_N": sp,
                                 "plant": overrides, "seed": seed,
                                 "duration_s": config.duration_s, "settle_s": config.settle_s,
                                 "window_s": config.window_s},
                                cost_s=config.duration_s * 0.05))
    if profiles:
        for ctrl in config.controllers:
            out.append(Task(f"working_space/windup/{ctrl}", run_profile,
                            {"controller": ctrl, "model": model, "kind": "windup",
                             "seed": config.seed}, cost_s=3.0))
            out.append(Task(f"working_space/staircase/{ctrl}", run_profile,
                            {"controller": ctrl, "model": model, "kind": "staircase",
                             "plant": PLANTS["stiff + soft stamp"], "seed": config.seed},
                            cost_s=3.0))
    return out


def _mean(rows: list[dict], key: str) -> list[float] | None:
    vals = [r[key] for r in rows if r is not None]
    return np.mean(np.asarray(vals, dtype=float), axis=0).tolist() if vals else None


def assemble(config: WorkingSpaceConfig, outcomes: dict[str, TaskOutcome]) -> dict[str, Any]:
    """The matrix as JSON: per plant, set point and controller the seed means; per plant the
    worst reachable cell; the windup and staircase cases; the errors of failed tasks."""
    errors = {k: o.error for k, o in outcomes.items() if not o.ok}
    plants = {}
    for name in config.plants:
        reach_o = outcomes.get(f"working_space/{name}/reachable")
        reach = reach_o.value if reach_o is not None and reach_o.ok else [None] * len(
            config.set_points_N)
        cells = []
        for sp, ok in zip(config.set_points_N, reach, strict=True):
            cell: dict[str, Any] = {"set_point_N": list(sp), "reachable": ok}
            for ctrl in config.controllers:
                rows = [outcomes[_key(name, sp, ctrl, s)].value
                        for s in range(config.seeds)
                        if outcomes.get(_key(name, sp, ctrl, s)) is not None
                        and outcomes[_key(name, sp, ctrl, s)].ok]
                if not rows:
                    cell[ctrl] = None
                    continue
                status: Counter = Counter()
                for r in rows:
                    status.update(r["status_counts"])
                cell[ctrl] = {
                    "n_seeds": len(rows),
                    "rmse_N": _mean(rows, "rmse_N"),
                    "steady_state_error_N": _mean(rows, "steady_state_error_N"),
                    "true_force_rmse_N": _mean(rows, "true_force_rmse_N"),
                    "true_force_steady_state_error_N": _mean(rows,
                                                             "true_force_steady_state_error_N"),
                    "status_counts": dict(status),
                    "faults": sorted({f for r in rows for f in r["faults"]}),
                }
            cells.append(cell)
        worst = {}
        for ctrl in config.controllers:
            vals = [max(abs(v) for v in c[ctrl]["steady_state_error_N"]) for c in cells
                    if c.get("reachable") and c.get(ctrl)]
            rm = [max(c[ctrl]["rmse_N"]) for c in cells if c.get("reachable") and c.get(ctrl)]
            worst[ctrl] = {"max_abs_steady_state_error_N": max(vals) if vals else None,
                           "max_rmse_N": max(rm) if rm else None}
        plants[name] = {"overrides": config.plants[name], "cells": cells, "worst_reachable": worst}
    profiles = {k.split("/", 1)[1]: o.value for k, o in outcomes.items()
                if ("/windup/" in k or "/staircase/" in k) and o.ok}
    return {
        "config": {"set_points_N": [list(p) for p in config.set_points_N],
                   "controllers": list(config.controllers), "seeds": config.seeds,
                   "duration_s": config.duration_s, "settle_s": config.settle_s,
                   "window_s": config.window_s, "actuator_margin": config.actuator_margin,
                   "windup": {"high_N": list(WINDUP_HIGH_N), "high_s": WINDUP_HIGH_S,
                              "back_s": WINDUP_BACK_S, "level_N": WINDUP_LEVEL_N}},
        "plants": plants,
        "profiles": profiles,
        "errors": errors,
    }
