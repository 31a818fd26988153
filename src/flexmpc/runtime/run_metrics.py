"""The figures of a run, from its trace, by :func:`flexmpc.sim.metrics.error_metrics`.

The runner keeps the trace in memory (time, force, reference, web, rejected, set point: 88 bytes a period,
32 MB an hour at 10 ms) and calls :func:`run_metrics` once at the end.  Every tracking figure is the one
of ``flexmpc simulate`` (same function, same definition) over three windows of the run: the whole
run (approach included), after the settling time, and while engaged; the web figures are the
engaged periods within a second of a web speed or tension change. Each figure over its periods is
:func:`flexmpc.sim.metrics.error_metrics`, so a run's RMSE means what a simulation's does.  The
readings the supervisor rejected (NaN, infinite, out of range such as 1e308, a spike, ...) are
left out of every figure (:func:`flexmpc.sim.metrics.counted_rows`) and counted in
``rejected_samples``: a figure never turns null because a broken cell once read nonsense.
"""

from __future__ import annotations

import numpy as np

from flexmpc._json import jsonable
from flexmpc.sim.metrics import counted_rows, error_metrics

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
    rejected: np.ndarray | None = None,
    setpoint_N: np.ndarray | None = None,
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
    rejected : ndarray of bool, shape (n,), optional
        The periods whose reading the supervisor rejected; left out of every figure and counted
        (default: the non-finite readings).
    setpoint_N : ndarray, shape (n, 2), optional
        The set point the controller was given each period (the reference rate-limited by the
        supervisor's shaper), N: ``rmse_setpoint_engaged_N`` compares each engaged reading with
        the set point it answers (the period before's).

    Returns
    -------
    dict
        ``mean_force_N``, ``peak_to_peak_force_N``, ``rmse_N``, ``max_abs_error_N`` (whole
        run), ``settle_s``, ``rmse_settled_N``, ``rmse_engaged_N``, ``max_abs_error_engaged_N``,
        ``engaged_periods``, ``rejected_samples`` (readings left out as rejected),
        ``rmse_setpoint_engaged_N`` (with ``setpoint_N``: the controller's own tracking, the
        shaper's lag behind a step left out), and
        ``web_transients`` {``speed_changing``, ``tension_changing``:
        {``periods``, ``rmse_N``, ``max_abs_error_N``}} (engaged periods within 1 s of a speed
        change over 1 mm/s or a tension change over 0.5 N).
    """
    t = np.asarray(time_s, dtype=float).reshape(-1)
    y = np.asarray(y_N, dtype=float).reshape(-1, 2)
    r = np.asarray(reference_N, dtype=float).reshape(-1, 2)
    ok, n_rejected = counted_rows(y, r, rejected)
    eng = ok & (np.asarray(engaged, dtype=bool) if engaged is not None else ok)
    whole = error_metrics(y, r, ok)
    engaged_m = error_metrics(y, r, eng)
    out: dict = {
        "mean_force_N": whole["mean_force_N"],
        "peak_to_peak_force_N": whole["peak_to_peak_force_N"],
        "rmse_N": whole["rmse_N"],
        "max_abs_error_N": whole["max_abs_error_N"],
        "settle_s": float(settle_s),
        "rmse_settled_N": error_metrics(y, r, ok & (t >= settle_s))["rmse_N"],
        "rmse_engaged_N": engaged_m["rmse_N"],
        "max_abs_error_engaged_N": engaged_m["max_abs_error_N"],
        "engaged_periods": engaged_m["n_samples"],
        "rejected_samples": n_rejected,
    }
    if setpoint_N is not None:
        sp = np.asarray(setpoint_N, dtype=float).reshape(-1, 2)
        answered = np.vstack([np.full((1, 2), np.nan), sp[:-1]]) if sp.shape[0] else sp
        sel = eng & np.all(np.isfinite(answered), axis=1)
        out["rmse_setpoint_engaged_N"] = error_metrics(y, np.nan_to_num(answered), sel)["rmse_N"]
    n = max(1, int(round(1.0 / period_s)))
    web = {}
    for name, x, thr in (("speed_changing", web_speed_mm_per_s, SPEED_CHANGE_MM_PER_S),
                         ("tension_changing", web_tension_N, TENSION_CHANGE_N)):
        if x is None:
            continue
        sel = error_metrics(y, r, eng & _changing(np.asarray(x, dtype=float).reshape(-1), n, thr))
        web[name] = {"periods": sel["n_samples"], "rmse_N": sel["rmse_N"],
                     "max_abs_error_N": sel["max_abs_error_N"]}
    out["web_transients"] = web
    return jsonable(out)
