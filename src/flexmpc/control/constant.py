"""The open-loop "controller": a constant command."""

from __future__ import annotations

import numpy as np

from flexmpc.control.protocol import ControllerInfo
from flexmpc.errors import InputError

__all__ = ["ConstantController"]


class ConstantController:
    """Holds a fixed command; the open-loop case of the closed-loop machinery.

    Parameters
    ----------
    u_V : array_like, shape (2,)
        Command (inner, outer), V.
    """

    preview_steps = 1
    #: An open-loop command follows no reference: the supervisor judges no tracking of it and
    #: lifts off by the retract ramp alone.
    tracks_reference = False

    def __init__(self, u_V) -> None:
        u = np.asarray(u_V, dtype=float)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise InputError(f"u_V must be two finite voltages (inner, outer), got {u_V!r}")
        self.u_V = u
        self.last_info = ControllerInfo()

    def reset(self, y_past: np.ndarray, u_past: np.ndarray) -> None:
        self.last_info = ControllerInfo()

    def step(self, y_measured: np.ndarray, reference_future: np.ndarray) -> np.ndarray:
        y = np.asarray(y_measured, dtype=float)
        if y.shape != (2,) or not np.all(np.isfinite(y)):
            raise InputError(
                f"y_measured must be two finite forces (inner, outer) in N, got {y_measured!r}"
            )
        r = np.asarray(reference_future, dtype=float)
        if r.ndim != 2 or r.shape[1] != 2 or r.shape[0] < 1 or not np.all(np.isfinite(r)):
            raise InputError(
                f"reference_future must be finite rows of (inner, outer) N, got shape {r.shape}"
            )
        return self.u_V.copy()
