"""The ``Plant`` protocol: what every plant (the twin, a real machine's adapter) offers."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Plant"]


@runtime_checkable
class Plant(Protocol):
    """A two-input, two-output plant sampled at ``control_period_s``.

    Attributes
    ----------
    control_period_s : float
        Sample and control period, s.
    input_names, output_names : tuple of str
        ``("u_inner_V", "u_outer_V")`` and ``("force_inner_N", "force_outer_N")``.
    input_limits_V : ndarray, shape (2, 2)
        Per channel ``[min, max]`` command, V.
    """

    control_period_s: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    input_limits_V: np.ndarray

    def reset(self, *, seed: int | None = None) -> np.ndarray:
        """Restart; return the first measurement, shape (2,), N."""
        ...

    def step(self, u: np.ndarray) -> np.ndarray:
        """Apply ``u`` (shape (2,), V) for one period; return the measurement, shape (2,), N."""
        ...
