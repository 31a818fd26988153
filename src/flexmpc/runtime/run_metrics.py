"""The figures of a run, computed once from its trace: forces, errors, engagement, web transients.

The runner keeps the trace in memory (time, force, reference, 40 bytes a period: 14 MB an hour at
10 ms) and calls :func:`run_metrics` once at the end, so every run figure is defined here and
nowhere else in the runtime.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["run_metrics", "jsonable_floats"]


def jsonable_floats(a) -> list:
    """A float array as a list with ``None`` for non-finite values (JSON has no NaN)."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(a, dtype=float).reshape(-1)]


def _rmse(err: np.ndarray) -> np.ndarray:
    if err.shape[0] == 0:
        return np.full(2, np.nan)
    return np.sqrt(np.mean(err**2, axis=0))


def _changing(x: np.ndarray, n: int, threshold: float) -> np.ndarray:
    """Periods where ``x`` differs by more than ``threshold`` from its value ``n`` periods before
    or after (a moving set point, seen from both sides)."""
    out = np.zeros(x.shape[0], dtype=bool)
    if x.shape[0] <= n or not np.any(np.isfinite(x)):
        return out
    d = np.abs(x[n:] - x[:-n]) > threshold
    out[n:] |= d
    out[:-n] |= d
    return out


def run_metrics(
    time_s: np.ndarray,
    y_N: np.ndarray,
    reference_N: np.ndarray,
    *,
    engaged: np.ndarray | None = None,
    settle_s: float = 0.0,
    period_s: float = 0.01,
    web_speed_mm_per_s: np.ndarray | None = None,
    web_tension_N: np.ndarray | None = None,
) -> dict:
    """The force figures of a run.

    Parameters
    ----------
    time_s : ndarray, shape (n,)
        Run time of each period, s.
    y_N, reference_N : ndarray, shape (n, 2)
        Measured force and reference, N (periods with a non-finite reading are left out).
    engaged : ndarray of bool, shape (n,), optional
        The periods in which the roller was engaged (set point at the reference, before any
        lift-off); ``rmse_engaged_N`` and the web figures count only these.
    settle_s : float
        ``rmse_settled_N`` counts the periods from this run time on, s.
    period_s : float
        Control period, s (the web figures look 1 s back and ahead).
    web_speed_mm_per_s, web_tension_N : ndarray, shape (n,), optional
        The web's speed and tension where the machine reports them.

    Returns
    -------
    dict
        ``mean_force_N``, ``peak_to_peak_force_N``, ``rmse_N`` (whole run), ``rmse_settled_N``,
        ``settle_s``, ``rmse_engaged_N``, ``max_abs_error_engaged_N``, ``engaged_periods`` and
        ``web_transients`` {``speed_changing``, ``tension_changing``: {``periods``, ``rmse_N``,
        ``max_abs_error_N``}} (periods within 1 s of a speed change over 1 mm/s or a tension
        change over 0.5 N, engaged only).
    """
    t = np.asarray(time_s, dtype=float).reshape(-1)
    y = np.asarray(y_N, dtype=float).reshape(-1, 2)
    r = np.asarray(reference_N, dtype=float).reshape(-1, 2)
    ok = np.all(np.isfinite(y), axis=1) & np.all(np.isfinite(r), axis=1)
    eng = ok & (np.asarray(engaged, dtype=bool) if engaged is not None else ok)
    err = r - y
    yo = y[ok]
    out: dict = {
        "mean_force_N": jsonable_floats(yo.mean(axis=0) if yo.size else np.full(2, np.nan)),
        "peak_to_peak_force_N": jsonable_floats(np.ptp(yo, axis=0) if yo.size else np.full(2, np.nan)),
        "rmse_N": jsonable_floats(_rmse(err[ok])),
        "settle_s": float(settle_s),
        "rmse_settled_N": jsonable_floats(_rmse(err[ok & (t >= settle_s)])),
        "rmse_engaged_N": jsonable_floats(_rmse(err[eng])),
        "max_abs_error_engaged_N": jsonable_floats(
            np.max(np.abs(err[eng]), axis=0) if eng.any() else np.full(2, np.nan)
        ),
        "engaged_periods": int(eng.sum()),
    }
    n = max(1, int(round(1.0 / period_s)))
    web = {}
    for name, x, thr in (("speed_changing", web_speed_mm_per_s, 1.0),
                         ("tension_changing", web_tension_N, 0.5)):
        if x is None:
            continue
        sel = eng & _changing(np.asarray(x, dtype=float).reshape(-1), n, thr)
        web[name] = {
            "periods": int(sel.sum()),
            "rmse_N": jsonable_floats(_rmse(err[sel])),
            "max_abs_error_N": jsonable_floats(
                np.max(np.abs(err[sel]), axis=0) if sel.any() else np.full(2, np.nan)
            ),
        }
    out["web_transients"] = web
    return out
