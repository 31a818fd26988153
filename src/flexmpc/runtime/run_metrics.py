"""The figures of a run, from its trace, by :func:`flexmpc.sim.metrics.tracking_metrics`.

The runner keeps the trace in memory (time, force, reference, web: 64 bytes a period, 23 MB an
hour at 10 ms) and calls :func:`run_metrics` once at the end.  Every tracking figure is the one
of ``flexmpc simulate`` (same function, same definition) over three windows of the run: the whole
run (approach included), after the settling time, and while engaged; the web figures are the
engaged periods within a second of a web speed or tension change.
"""

from __future__ import annotations

import numpy as np

from flexmpc._json import jsonable
from flexmpc.sim.metrics import tracking_metrics

__all__ = ["run_metrics"]

#: A web speed change over this within a second marks a speed transient, mm/s.
SPEED_CHANGE_MM_PER_S = 1.0
#: A web tension change over this within a second marks a tension transient, N.
TENSION_CHANGE_N = 0.5


def _changing(x: np.ndarray, n: int, threshold: float) -> np.ndarray:
    """Periods where ``x`` differs by more than ``threshold`` from its value ``n`` periods before
    or after (a moving set point, seen from both sides)."""
    out = np.zeros(x.shape[0], dtype=bool)
    if x.shape[0] <= n:
        return out
    d = np.abs(x[n:] - x[:-n]) > threshold
    out[n:] |= d
    out[:-n] |= d
    return out


def _figures(t: np.ndarray, y: np.ndarray, r: np.ndarray, sel: np.ndarray) -> dict:
    if not sel.any():
        return {"periods": 0, "rmse_N": [None, None], "max_abs_error_N": [None, None]}
    m = tracking_metrics(t[sel], y[sel], r[sel])
    return {"periods": int(sel.sum()), "rmse_N": m["rmse_N"],
            "max_abs_error_N": m["max_abs_error_N"]}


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
        lift-off); default all.
    settle_s : float
        ``rmse_settled_N`` counts the periods from this run time on, s.
    period_s : float
        Control period, s (the web figures look 1 s back and ahead).
    web_speed_mm_per_s, web_tension_N : ndarray, shape (n,), optional
        The web's speed and tension where the machine reports them.

    Returns
    -------
    dict
        ``mean_force_N``, ``peak_to_peak_force_N``, ``rmse_N``, ``max_abs_error_N`` (whole
        run), ``settle_s``, ``rmse_settled_N``, ``rmse_engaged_N``, ``max_abs_error_engaged_N``,
        ``engaged_periods``, and ``web_transients`` {``speed_changing``, ``tension_changing``:
        {``periods``, ``rmse_N``, ``max_abs_error_N``}} (engaged periods within 1 s of a speed
        change over 1 mm/s or a tension change over 0.5 N).
    """
    t = np.asarray(time_s, dtype=float).reshape(-1)
    y = np.asarray(y_N, dtype=float).reshape(-1, 2)
    r = np.asarray(reference_N, dtype=float).reshape(-1, 2)
    ok = np.all(np.isfinite(y), axis=1) & np.all(np.isfinite(r), axis=1)
    eng = ok & (np.ones_like(ok) if engaged is None else np.asarray(engaged, dtype=bool))
    nan2 = [None, None]
    whole = tracking_metrics(t[ok], y[ok], r[ok]) if ok.any() else {}
    settled = ok & (t >= settle_s)
    e = _figures(t, y, r, eng)
    out: dict = {
        "mean_force_N": whole.get("mean_force_N", nan2),
        "peak_to_peak_force_N": whole.get("peak_to_peak_force_N", nan2),
        "rmse_N": whole.get("rmse_N", nan2),
        "max_abs_error_N": whole.get("max_abs_error_N", nan2),
        "settle_s": float(settle_s),
        "rmse_settled_N": _figures(t, y, r, settled)["rmse_N"],
        "rmse_engaged_N": e["rmse_N"],
        "max_abs_error_engaged_N": e["max_abs_error_N"],
        "engaged_periods": e["periods"],
    }
    n = max(1, int(round(1.0 / period_s)))
    web = {}
    for name, x, thr in (("speed_changing", web_speed_mm_per_s, SPEED_CHANGE_MM_PER_S),
                         ("tension_changing", web_tension_N, TENSION_CHANGE_N)):
        if x is not None:
            sel = eng & _changing(np.asarray(x, dtype=float).reshape(-1), n, thr)
            web[name] = _figures(t, y, r, sel)
    out["web_transients"] = web
    return jsonable(out)
