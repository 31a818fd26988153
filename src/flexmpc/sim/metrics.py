"""Metrics of a closed-loop run: pure functions of a :class:`~flexmpc.sim.SimResult`."""

from __future__ import annotations

import numpy as np

from flexmpc.sim.closed_loop import SimResult

__all__ = ["mean_force_N", "peak_to_peak_force_N", "rmse_N"]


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
