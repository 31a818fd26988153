"""Accuracy of an identified model on a test record: one-step, multi-step and free-run RMSE."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

__all__ = ["rmse_summary", "evaluate_narx", "rmse_by_force_band"]

#: Width of the force bands of :func:`rmse_by_force_band`, N.
FORCE_BAND_N = 2.0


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


def rmse_by_force_band(error_N: np.ndarray, y_N: np.ndarray, *, band_N: float = FORCE_BAND_N
                       ) -> list[dict[str, Any]]:
    """One-step RMSE per band of measured force, per end: where in the working space the model
    is accurate.

    Parameters
    ----------
    error_N : ndarray, shape (m, 2)
        Prediction errors, N.
    y_N : ndarray, shape (m, 2)
        The measured forces they belong to, N.
    band_N : float
        Band width, N; bands start at multiples of it.

    Returns
    -------
    list of dict
        Per band with samples: ``{"band_N": [low, high], "n": [inner, outer],
        "rmse_N": [inner, outer]}`` (``None`` for an end with no sample in the band).
    """
    e = np.asarray(error_N, dtype=float)
    y = np.asarray(y_N, dtype=float)
    idx = np.floor(y / band_N).astype(int)
    rows = []
    for b in range(int(idx.min()), int(idx.max()) + 1):
        n, rmse = [], []
        for c in range(2):
            sel = idx[:, c] == b
            n.append(int(sel.sum()))
            rmse.append(float(np.sqrt(np.mean(e[sel, c] ** 2))) if sel.any() else None)
        if sum(n):
            rows.append({"band_N": [b * band_N, (b + 1) * band_N], "n": n, "rmse_N": rmse})
    return rows
