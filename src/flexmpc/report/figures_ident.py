"""Identification figures: measured against predicted forces and the error, like paper Fig. 7."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexmpc.errors import InputError
from flexmpc.report.figures import END_COLORS, END_NAMES, new_figure, save_figure

__all__ = ["plot_identification"]


def plot_identification(
    time_s: np.ndarray,
    y_N: np.ndarray,
    prediction_N: np.ndarray,
    path: str | Path,
    *,
    lag: int = 2,
    window_s: float | None = None,
    title: str | None = None,
) -> Path:
    """Actual and predicted forces of both ends (a, b) and the prediction errors (c, d).

    Parameters
    ----------
    time_s : ndarray, shape (n,)
        Sample times of the test record, s.
    y_N : ndarray, shape (n, 2)
        Measured forces (inner, outer), N.
    prediction_N : ndarray, shape (n - lag, 2)
        One-step predictions of samples ``lag ... n - 1``, N.
    path : path of the PNG
    lag : int
        Samples before the first prediction (the model's ``max_lag``).
    window_s : float, optional
        Plot only the first ``window_s`` seconds (default: everything).
    title : str, optional

    Returns
    -------
    Path
    """
    t = np.asarray(time_s, dtype=float)
    y = np.asarray(y_N, dtype=float)
    p = np.asarray(prediction_N, dtype=float)
    if y.ndim != 2 or y.shape[1] != 2 or t.shape != (y.shape[0],):
        raise InputError(f"time_s (n,) and y_N (n, 2) expected, got {t.shape} and {y.shape}")
    if p.shape != (y.shape[0] - lag, 2):
        raise InputError(f"prediction_N must have shape {(y.shape[0] - lag, 2)}, got {p.shape}")
    t = t[lag:] - t[0]
    y = y[lag:]
    if window_s is not None:
        keep = t <= t[0] + window_s
        t, y, p = t[keep], y[keep], p[keep]
    err = y - p
    fig, axes = new_figure(2, 2, width_in=12, height_in=6.5)
    for k in range(2):
        ax = axes[0, k]
        ax.plot(t, y[:, k], color="0.3", lw=1.2, label="actual")
        ax.plot(t, p[:, k], color=END_COLORS[k], lw=0.9, ls="--", label="predicted")
        ax.set_title(f"({'ab'[k]}) {END_NAMES[k]} flexure")
        ax.set_ylabel("force (N)")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[1, k]
        rmse = float(np.sqrt(np.mean(err[:, k] ** 2)))
        ax.plot(t, err[:, k], color=END_COLORS[k], lw=0.7)
        ax.set_title(f"({'cd'[k]}) {END_NAMES[k]} error, RMSE {rmse:.4f} N")
        ax.set_ylabel("error (N)")
        ax.set_xlabel("time in the test record (s)")
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)
