"""Linear scaling of commands and forces to [-1, 1] (the paper's normalisation), in one place."""

from __future__ import annotations

import numpy as np

from flexmpc.errors import InputError

__all__ = ["MinMaxScaler", "as_signal"]


def as_signal(name: str, value: object, *, min_rows: int = 1) -> np.ndarray:
    """``value`` as a finite float array of shape (n, 2) with n >= ``min_rows``.

    Raises
    ------
    InputError
        Naming ``name``, the offending shape or the first non-finite entry.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a numeric array of shape (n, 2), got {value!r}") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InputError(f"{name} must have shape (n, 2) (inner, outer), got shape {arr.shape}")
    if arr.shape[0] < min_rows:
        raise InputError(f"{name} needs at least {min_rows} rows, got {arr.shape[0]}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InputError(f"{name}[{row}, {col}] must be finite, got {arr[row, col]}")
    return arr


class MinMaxScaler:
    """Maps each channel of ``u`` (V) and ``y`` (N) linearly so its training range is [-1, 1].

    Attributes
    ----------
    u_min_, u_max_ : ndarray, shape (2,)
        Training range of the commands, V.
    y_min_, y_max_ : ndarray, shape (2,)
        Training range of the forces, N.
    """

    def __init__(self) -> None:
        self.u_min_: np.ndarray
        self.u_max_: np.ndarray
        self.y_min_: np.ndarray
        self.y_max_: np.ndarray

    @classmethod
    def from_ranges(
        cls, u_min: np.ndarray, u_max: np.ndarray, y_min: np.ndarray, y_max: np.ndarray
    ) -> MinMaxScaler:
        """A scaler with given ranges (each shape (2,), min < max)."""
        s = cls()
        for name, lo, hi in (("u", u_min, u_max), ("y", y_min, y_max)):
            lo = np.asarray(lo, dtype=float)
            hi = np.asarray(hi, dtype=float)
            if lo.shape != (2,) or hi.shape != (2,):
                raise InputError(f"{name} range must have shape (2,), got {lo.shape}, {hi.shape}")
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
                raise InputError(
                    f"{name} range must be finite with max > min, got {lo.tolist()}, {hi.tolist()}"
                )
            setattr(s, f"{name}_min_", lo.copy())
            setattr(s, f"{name}_max_", hi.copy())
        return s

    def fit(self, u: np.ndarray, y: np.ndarray) -> MinMaxScaler:
        """Fit the ranges on training data ``u`` (n, 2) V and ``y`` (n, 2) N.

        A constant channel gets a unit-wide range centred on its value.
        """
        u = as_signal("u", u)
        y = as_signal("y", y)
        for name, arr in (("u", u), ("y", y)):
            lo, hi = arr.min(axis=0), arr.max(axis=0)
            flat = hi - lo <= 1e-12 * np.maximum(1.0, np.abs(hi))
            lo = np.where(flat, lo - 0.5, lo)
            hi = np.where(flat, hi + 0.5, hi)
            setattr(self, f"{name}_min_", lo)
            setattr(self, f"{name}_max_", hi)
        return self

    def _check(self) -> None:
        if not hasattr(self, "u_min_"):
            raise InputError("the scaler is not fitted; call fit(u, y) first")

    def scale_u(self, u: np.ndarray) -> np.ndarray:
        """Commands (..., 2) V to scaled units."""
        self._check()
        return 2.0 * (np.asarray(u, dtype=float) - self.u_min_) / (self.u_max_ - self.u_min_) - 1.0

    def unscale_u(self, us: np.ndarray) -> np.ndarray:
        """Scaled commands (..., 2) to V."""
        self._check()
        return (np.asarray(us, dtype=float) + 1.0) * 0.5 * (self.u_max_ - self.u_min_) + self.u_min_

    def scale_y(self, y: np.ndarray) -> np.ndarray:
        """Forces (..., 2) N to scaled units."""
        self._check()
        return 2.0 * (np.asarray(y, dtype=float) - self.y_min_) / (self.y_max_ - self.y_min_) - 1.0

    def unscale_y(self, ys: np.ndarray) -> np.ndarray:
        """Scaled forces (..., 2) to N."""
        self._check()
        return (np.asarray(ys, dtype=float) + 1.0) * 0.5 * (self.y_max_ - self.y_min_) + self.y_min_

    @property
    def y_half_range_N(self) -> np.ndarray:
        """``(y_max_ - y_min_) / 2``, shape (2,), N: one scaled unit of force in newtons."""
        self._check()
        return 0.5 * (self.y_max_ - self.y_min_)

    def to_dict(self) -> dict[str, list[float]]:
        """JSON-ready ranges."""
        self._check()
        return {
            "u_min_V": self.u_min_.tolist(),
            "u_max_V": self.u_max_.tolist(),
            "y_min_N": self.y_min_.tolist(),
            "y_max_N": self.y_max_.tolist(),
        }
