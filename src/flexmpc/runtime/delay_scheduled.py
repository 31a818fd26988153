"""A controller whose settings follow the loop delay the run measures.

A PID is tuned for one loop delay and rings on a longer loop (``docs/control.md``, "Delay
margin"). Where the delay is not known before the run (a machine over OPC UA, a controller
without a model that would carry it), :class:`DelayScheduled` drives with the settings for the
delay it was built for and, when the supervisor has established the loop's delay from its first
measured periods (:class:`~flexmpc.runtime.loop_delay.LoopDelayWatch`), switches to the
controller built for that delay, reset from the supervisor's history (bumpless). The supervisor
calls :meth:`DelayScheduled.set_loop_delay` once, before the hand-over of an engaging run.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["DelayScheduled"]


class DelayScheduled:
    """Drive with ``build(d)``, the controller for the loop delay ``d`` the run established.

    Parameters
    ----------
    build : callable
        ``build(loop_delay_periods or None)`` -> Controller (``None``: the delay not known).
    label : callable, optional
        ``label(loop_delay_periods or None)`` -> the name of the settings it gives (the run
        JSON's ``pid_gains``).
    """

    def __init__(self, build: Callable[[int | None], Any],
                 label: Callable[[int | None], str] | None = None) -> None:
        self._build = build
        self._label = label or (lambda d: "registry")
        self.loop_delay_periods: int | None = None
        self.inner = build(None)
        self._reset = False

    # the Controller protocol, from the controller that drives now
    @property
    def preview_steps(self) -> int:
        return int(getattr(self.inner, "preview_steps", 1))

    @property
    def last_info(self):
        return self.inner.last_info

    @property
    def tracks_reference(self) -> bool:
        return bool(getattr(self.inner, "tracks_reference", True))

    @property
    def settings_label(self) -> str:
        """The name of the settings it drives with (``registry`` until a delay is known)."""
        return self._label(self.loop_delay_periods)

    def reset(self, y_past: np.ndarray, u_past: np.ndarray) -> None:
        self.inner.reset(y_past, u_past)
        self._reset = True

    def step(self, y: np.ndarray, r_future: np.ndarray) -> np.ndarray:
        return self.inner.step(y, r_future)

    def set_loop_delay(self, loop_delay_periods: int, y_past: np.ndarray,
                       u_past: np.ndarray) -> bool:
        """Switch to the controller for ``loop_delay_periods``; a controller already reset is
        reset again from ``y_past``/``u_past`` (the supervisor's history), so the switch
        is bumpless. Returns whether the settings changed."""
        d = int(loop_delay_periods)
        if d == self.loop_delay_periods:
            return False
        same = self._label(d) == self._label(self.loop_delay_periods)
        y_past = np.asarray(y_past, dtype=float)
        if not same and self._reset and not (y_past.size and np.all(np.isfinite(y_past))):
            return False  # driving, and no history to start the new one from: keep this one
        self.loop_delay_periods = d
        if same:
            return False
        new = self._build(d)
        if self._reset:
            new.reset(y_past, np.asarray(u_past, dtype=float))
        self.inner = new
        return True
