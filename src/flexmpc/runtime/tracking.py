"""Tracking loss judged on a window: the RMS error of each end over the last ``window_s``.

A controller that oscillates across the set point (a limit cycle) passes through it every half
cycle, so a rule that resets whenever one sample is close never fires; the RMS over a window
does not reset, and it needs no pause in the set point's motion, so ramps, sines and profiles are
watched too.  :class:`TrackingWindow` is a function block: :meth:`TrackingWindow.update` takes
one period's error and returns the window's RMS per end once the window is full.
"""

from __future__ import annotations

import numpy as np

from flexmpc._validate import check_int

__all__ = ["TrackingWindow"]


class TrackingWindow:
    """Running RMS of the tracking error of two ends over the last ``periods`` periods.

    Parameters
    ----------
    periods : int
        Window length, periods (the supervisor's ``tracking_time_s`` over the period).

    Examples
    --------
    >>> w = TrackingWindow(4)
    >>> [w.update(np.array([1.0, 0.0])) for _ in range(4)][-1].tolist()
    [1.0, 0.0]
    """

    def __init__(self, periods: int) -> None:
        check_int("periods", periods, 1)
        self.periods = int(periods)
        self._e2 = np.zeros((self.periods, 2))
        self._sum = np.zeros(2)
        self._n = 0
        self._i = 0

    def clear(self) -> None:
        """Start a new window (at a hand-over or a change of controller)."""
        self._e2[:] = 0.0
        self._sum[:] = 0.0
        self._n = self._i = 0

    def update(self, error_N: np.ndarray) -> np.ndarray | None:
        """Add one period's error (set point minus force), N, shape (2,).

        Returns
        -------
        ndarray, shape (2,), or None
            The RMS error of each end over the window, N, once it holds ``periods`` periods;
            ``None`` before.  A non-finite error is not counted (the measurement checks act
            on it).
        """
        e = np.asarray(error_N, dtype=float).reshape(2)
        if not np.all(np.isfinite(e)):
            return self.rms_N
        e2 = e * e
        self._sum += e2 - self._e2[self._i]
        self._e2[self._i] = e2
        self._i = (self._i + 1) % self.periods
        self._n = min(self._n + 1, self.periods)
        if self._i == 0:  # once per window: the running sum re-added, so rounding never drifts
            self._sum = self._e2.sum(axis=0)
        return self.rms_N

    @property
    def rms_N(self) -> np.ndarray | None:
        """The window's RMS per end, N (``None`` until the window is full)."""
        if self._n < self.periods:
            return None
        return np.sqrt(np.maximum(self._sum, 0.0) / self.periods)
