"""Metrics of a closed-loop run: pure functions of a :class:`~flexmpc.sim.SimResult`."""

from __future__ import annotations

import numpy as np

from flexmpc._json import jsonable
from flexmpc.sim.closed_loop import SimResult

__all__ = [
    "mean_force_N",
    "peak_to_peak_force_N",
    "rmse_N",
    "rmse_true_N",
    "steady_state_error_N",
    "max_abs_error_N",
    "step_response_metrics",
    "solve_time_us",
    "status_counts",
    "summary",
]


def _window(result: SimResult, skip_s: float) -> slice:
    k0 = int(np.searchsorted(result.time_s, skip_s))
    return slice(k0, None)


def mean_force_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """Mean measured force per end after ``skip_s``, shape (2,), N."""
    return result.y_N[_window(result, skip_s)].mean(axis=0)


def peak_to_peak_force_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """Peak-to-peak measured force per end after ``skip_s``, shape (2,), N."""
    return np.ptp(result.y_N[_window(result, skip_s)], axis=0)


def rmse_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """RMS of reference minus measured force per end after ``skip_s``, shape (2,), N."""
    w = _window(result, skip_s)
    err = result.reference_N[w] - result.y_N[w]
    return np.sqrt(np.mean(err**2, axis=0))


def rmse_true_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """RMS of reference minus the twin's true contact force per end, shape (2,), N (nan if the
    plant does not report it)."""
    if result.true_force_N is None:
        return np.full(2, np.nan)
    w = _window(result, skip_s)
    err = result.reference_N[w] - result.true_force_N[w]
    return np.sqrt(np.mean(err**2, axis=0))


def steady_state_error_N(result: SimResult, window_s: float = 2.0) -> np.ndarray:
    """Mean of reference minus measured force over the last ``window_s`` of the run, (2,), N."""
    t_end = result.time_s[-1] + (result.time_s[1] - result.time_s[0] if result.time_s.size > 1
                                 else 0.0)
    w = _window(result, t_end - window_s - 1e-9)
    return np.mean(result.reference_N[w] - result.y_N[w], axis=0)


def max_abs_error_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """Largest absolute tracking error per end, shape (2,), N."""
    w = _window(result, skip_s)
    return np.max(np.abs(result.reference_N[w] - result.y_N[w]), axis=0)


def _steps(r: np.ndarray, min_jump_N: float) -> np.ndarray:
    return np.where(np.abs(np.diff(r)) > min_jump_N)[0] + 1


def step_response_metrics(
    result: SimResult, *, min_jump_N: float = 0.5, lookback_steps: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Overshoot (%) and 10-90 % rise time (ms) per end, averaged over the reference's steps.

    A step is a jump of more than ``min_jump_N`` between two samples of the reference.  For a
    step at sample ``k`` from ``r0`` to ``r1``, over the samples from ``k - lookback_steps``
    (a previewing controller may move early) to the next step: overshoot is the largest
    excursion past ``r1`` in the step's direction in % of ``|r1 - r0|`` (0 if none); rise time
    is the time from the first crossing of 10 % of the change to the first of 90 %.

    Returns
    -------
    overshoot_pct, rise_time_ms : ndarray, shape (2,)
        nan where the reference has no step (or the response never reached 90 %).
    """
    dt = float(result.time_s[1] - result.time_s[0]) if result.time_s.size > 1 else 1.0
    over = np.full(2, np.nan)
    rise = np.full(2, np.nan)
    for c in range(2):
        r, y = result.reference_N[:, c], result.y_N[:, c]
        ks = _steps(r, min_jump_N)
        os_list, rt_list = [], []
        for i, k in enumerate(ks):
            end = ks[i + 1] if i + 1 < len(ks) else r.size
            start = max(k - lookback_steps, ks[i - 1] if i > 0 else 0)
            r0, r1 = r[k - 1], r[k]
            d = r1 - r0
            seg = (y[start:end] - r0) / d  # 0 before, 1 at the new level
            os_list.append(max(0.0, float(np.max(seg[k - start :]) - 1.0)) * 100.0)
            above10 = np.nonzero(seg >= 0.1)[0]
            above90 = np.nonzero(seg >= 0.9)[0]
            if above10.size and above90.size:
                rt_list.append((above90[0] - above10[0]) * dt * 1e3)
        if os_list:
            over[c] = float(np.mean(os_list))
        if rt_list:
            rise[c] = float(np.mean(rt_list))
    return over, rise


def solve_time_us(result: SimResult) -> dict:
    """Controller step time: ``{"median", "p99", "max"}``, microseconds."""
    t = result.solve_time_s * 1e6
    return {"median": float(np.median(t)), "p99": float(np.percentile(t, 99)),
            "max": float(np.max(t))}


def status_counts(result: SimResult) -> dict:
    """How many steps ended with each controller status."""
    out: dict[str, int] = {}
    for s in result.status:
        out[s] = out.get(s, 0) + 1
    return out


def summary(result: SimResult) -> dict:
    """Every metric of a run, JSON-ready (units in the keys; ``None`` where undefined).

    Keys: ``rmse_N`` (inner, outer), ``rmse_mean_N``, ``rmse_true_force_N``,
    ``steady_state_error_N``, ``overshoot_pct``, ``rise_time_ms``, ``max_abs_error_N``,
    ``solve_time_us`` {median, p99, max}, ``status_counts``, ``iterations_mean``,
    ``cost_mean``.
    """
    rm = rmse_N(result)
    over, rise = step_response_metrics(result)
    costs = np.array([i.cost for i in result.info])
    iters = np.array([i.iterations for i in result.info])
    out = {
        "rmse_N": jsonable(rm),
        "rmse_mean_N": float(np.mean(rm)),
        "rmse_true_force_N": jsonable(rmse_true_N(result)),
        "steady_state_error_N": jsonable(steady_state_error_N(result)),
        "overshoot_pct": jsonable(over),
        "rise_time_ms": jsonable(rise),
        "max_abs_error_N": jsonable(max_abs_error_N(result)),
        "solve_time_us": solve_time_us(result),
        "status_counts": status_counts(result),
        "iterations_mean": float(np.mean(iters)),
        "cost_mean": float(np.nanmean(costs)) if np.any(np.isfinite(costs)) else None,
    }
    resid = [i.extra.get("terminal_residual_N") for i in result.info]
    if resid and resid[0] is not None:
        out["terminal_residual_N"] = {"median": float(np.median(resid)),
                                      "max": float(np.max(resid))}
    return out
