"""Checks of one measurement and one command: pure functions, the supervisor's building blocks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexmpc.errors import InputError

__all__ = ["MeasurementLimits", "check_measurement", "limit_command"]


@dataclass(frozen=True)
class MeasurementLimits:
    """What a plausible load-cell reading is.

    Attributes
    ----------
    range_N : tuple of float
        ``(min, max)`` force a cell may read, N.
    max_change_N : float
        Largest plausible change of one cell over one period, N (above it: a spike).
    max_imbalance_N : float
        Largest plausible difference between the two cells, N.
    frozen_periods : int
        A cell reading exactly the same value this many periods in a row is frozen.
    stale_periods : int
        A machine whose measurement counter has not advanced for this many periods is stale.
    """

    range_N: tuple[float, float] = (-5.0, 60.0)
    max_change_N: float = 10.0
    max_imbalance_N: float = 25.0
    frozen_periods: int = 50
    stale_periods: int = 3

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.range_N)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InputError(f"range_N must be two finite forces min < max, N, got {self.range_N!r}")
        for name in ("max_change_N", "max_imbalance_N"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive finite force, N, got {v!r}")
        for name in ("frozen_periods", "stale_periods"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise InputError(f"{name} must be an integer >= 1, got {v!r}")


_CELLS = ("inner", "outer")


def check_measurement(
    y_N: np.ndarray,
    previous_N: np.ndarray | None,
    limits: MeasurementLimits,
    *,
    unchanged_periods: np.ndarray | None = None,
    stale_periods: int = 0,
    previous_age_periods: int = 1,
) -> str:
    """Check one reading of the two load cells.

    Parameters
    ----------
    y_N : ndarray, shape (2,)
        The reading (inner, outer), N.
    previous_N : ndarray, shape (2,), or None
        The last reading that passed, N (``None``: no spike check).
    limits : MeasurementLimits
    unchanged_periods : ndarray of int, shape (2,), optional
        Per cell, for how many periods in a row the reading has not changed (frozen check).
    stale_periods : int
        For how many periods the machine's measurement counter has not advanced.
    previous_age_periods : int
        How many periods ago ``previous_N`` was read; the plausible change grows with it
        (``max_change_N`` per period), so a gap never turns every later reading into a spike.

    Returns
    -------
    str
        ``""`` when the reading is good, else the first failed check with the cell, e.g.
        ``"inner not finite"``, ``"outer out of range"``, ``"inner spike"``, ``"inner frozen"``,
        ``"cells inconsistent"``, ``"stale"``.
    """
    y = np.asarray(y_N, dtype=float)
    if y.shape != (2,):
        return f"wrong shape {y.shape}"
    if stale_periods >= limits.stale_periods:
        return "stale"
    finite = np.isfinite(y)
    if not finite.all():
        if not finite.any():
            return "both not finite"
        return f"{_CELLS[int(np.argmin(finite))]} not finite"
    lo, hi = limits.range_N
    for c in range(2):
        if not lo <= y[c] <= hi:
            return f"{_CELLS[c]} out of range"
    if previous_N is not None:
        allowed = limits.max_change_N * max(1, previous_age_periods)
        for c in range(2):
            if abs(y[c] - previous_N[c]) > allowed:
                return f"{_CELLS[c]} spike"
    if abs(y[0] - y[1]) > limits.max_imbalance_N:
        return "cells inconsistent"
    if unchanged_periods is not None:
        for c in range(2):
            if unchanged_periods[c] >= limits.frozen_periods:
                return f"{_CELLS[c]} frozen"
    return ""


def limit_command(
    u_V: np.ndarray, last_V: np.ndarray, limits_V: np.ndarray, max_step_V: np.ndarray
) -> np.ndarray:
    """Clip a command to the limits and to the rate limit.

    Parameters
    ----------
    u_V : ndarray, shape (2,)
        Wanted command, V; must be finite (the caller checks).
    last_V : ndarray, shape (2,)
        Command sent last period, V.
    limits_V : ndarray, shape (2, 2)
        Per channel ``[min, max]``, V.
    max_step_V : ndarray, shape (2,)
        Largest change per period, V.

    Returns
    -------
    ndarray, shape (2,)
        Within ``limits_V`` and within ``max_step_V`` of ``last_V`` (where ``last_V`` is itself
        within the limits).
    """
    u = np.minimum(np.maximum(u_V, last_V - max_step_V), last_V + max_step_V)
    return np.minimum(np.maximum(u, limits_V[:, 0]), limits_V[:, 1])
