"""Accuracy of an identified model on a test record: one-step, multi-step and free-run RMSE."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

__all__ = ["rmse_summary", "evaluate_narx"]


def rmse_summary(error_N: np.ndarray) -> dict[str, Any]:
    """RMSE per output and pooled over both.

    Parameters
    ----------
    error_N : ndarray, shape (m, 2)
        Prediction errors, N.

    Returns
    -------
    dict
        ``{"per_output": [inner, outer], "mean": pooled}``, N; ``mean`` is
        ``sqrt(mean(error**2))`` over both outputs (the RMSE of paper Table I).
    """
    e = np.asarray(error_N, dtype=float)
    return {
        "per_output": np.sqrt(np.mean(e * e, axis=0)).tolist(),
        "mean": float(np.sqrt(np.mean(e * e))),
    }


def evaluate_narx(model: Any, u: np.ndarray, y: np.ndarray, *, horizon_steps: int = 7) -> dict:
    """One-step, ``horizon_steps``-step and free-run test errors of a ``NarxNet``.

    Parameters
    ----------
    model : NarxNet
    u : ndarray, shape (n, 2)
        Test commands, V.
    y : ndarray, shape (n, 2)
        Test forces, N; the first ``max_lag`` samples are history only.
    horizon_steps : int
        The multi-step metric is the error of the prediction ``horizon_steps`` ahead from every
        start (outputs fed back inside the window).

    Returns
    -------
    dict
        ``one_step_rmse_N``, ``multi_step_rmse_N`` (with ``horizon_steps``), ``free_run_rmse_N``
        (each ``{"per_output", "mean"}``), ``predict_time_s`` (one-step prediction of the whole
        test record) and ``n_test``.
    """
    lag = model.max_lag
    t0 = time.perf_counter()
    pred = model.predict(u, y)
    predict_time_s = time.perf_counter() - t0
    one = rmse_summary(pred - y[lag:])
    ph = model.predict_horizon(u, y, horizon_steps)
    multi = rmse_summary(ph[:, -1] - y[lag + horizon_steps - 1 :])
    multi["horizon_steps"] = int(horizon_steps)
    free = model.simulate(u, y[:lag])
    free_run = rmse_summary(free[lag:] - y[lag:])
    return {
        "one_step_rmse_N": one,
        "multi_step_rmse_N": multi,
        "free_run_rmse_N": free_run,
        "predict_time_s": predict_time_s,
        "n_test": int(u.shape[0]),
    }
