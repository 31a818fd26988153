"""A NARX network as plain arrays: its weights, the linear scaling to [-1, 1] and its period."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexmpc.errors import InputError

__all__ = ["NarxWeights", "check_sample_period"]


def check_sample_period(model_period_s: float | None, control_period_s: float | None) -> None:
    """Refuse a loop period other than the one the model was identified at.

    Parameters
    ----------
    model_period_s : float or None
        The model's sample period, s (``None``: not recorded, nothing checked).
    control_period_s : float or None
        The loop's period, s (``None``: not known, nothing checked).

    Raises
    ------
    InputError
        Naming both periods, when both are known and differ by more than one part in 10^6.
    """
    if model_period_s is None or control_period_s is None:
        return
    t_model, t = float(model_period_s), float(control_period_s)
    if not math.isfinite(t) or abs(t - t_model) > 1e-6 * t_model:
        raise InputError(
            f"the model was identified at a sample period of {t_model:g} s but the control "
            f"period is {t:g} s; identify a model at {t:g} s or run the loop at {t_model:g} s"
        )


def _arr(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.ascontiguousarray(np.asarray(value, dtype=float))
    if arr.shape != shape:
        raise InputError(f"model {name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"model {name} holds non-finite values")
    return arr


@dataclass(frozen=True)
class NarxWeights:
    """Weights of a one-hidden-layer NARX network in scaled units, and its scaling.

    The network predicts ``y_s(k) = w2 @ tanh(w1 @ x(k) + b1) + b2`` from the scaled feature
    vector ``x(k) = [y_s(k-1), ..., y_s(k-n_y), u_s(k-1), ..., u_s(k-n_u)]`` (each a 2-vector,
    channel order inner, outer).  Scaling maps ``[u_min_V, u_max_V]`` and ``[y_min_N, y_max_N]``
    linearly onto [-1, 1], per channel.

    Attributes
    ----------
    w1 : ndarray, shape (hidden, 2 * (n_y + n_u))
    b1 : ndarray, shape (hidden,)
    w2 : ndarray, shape (2, hidden)
    b2 : ndarray, shape (2,)
    n_y, n_u : int
        Output and input lags.
    u_min_V, u_max_V : ndarray, shape (2,)
        Command range mapped to [-1, 1], V.
    y_min_N, y_max_N : ndarray, shape (2,)
        Force range mapped to [-1, 1], N.
    sample_period_s : float or None
        The sample period the network was identified at, s (``None``: not recorded).
    """

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    n_y: int
    n_u: int
    u_min_V: np.ndarray
    u_max_V: np.ndarray
    y_min_N: np.ndarray
    y_max_N: np.ndarray
    sample_period_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("n_y", "n_u"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"model {name} must be a positive integer, got {v!r}")
        w1 = np.ascontiguousarray(np.asarray(self.w1, dtype=float))
        if w1.ndim != 2 or w1.shape[1] != 2 * (self.n_y + self.n_u):
            raise InputError(
                f"model w1 must have shape (hidden, {2 * (self.n_y + self.n_u)}), got {w1.shape}"
            )
        h = w1.shape[0]
        object.__setattr__(self, "w1", _arr(w1, "w1", w1.shape))
        object.__setattr__(self, "b1", _arr(self.b1, "b1", (h,)))
        object.__setattr__(self, "w2", _arr(self.w2, "w2", (2, h)))
        object.__setattr__(self, "b2", _arr(self.b2, "b2", (2,)))
        for name in ("u_min_V", "u_max_V", "y_min_N", "y_max_N"):
            object.__setattr__(self, name, _arr(getattr(self, name), name, (2,)))
        if np.any(self.u_max_V <= self.u_min_V) or np.any(self.y_max_N <= self.y_min_N):
            raise InputError("model scaling ranges must have max > min per channel")
        if self.sample_period_s is not None:
            t = self.sample_period_s
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0.0 < t < 10.0:
                raise InputError(f"model sample_period_s must be in (0, 10) s, got {t!r}")
            object.__setattr__(self, "sample_period_s", float(t))

    # ------------------------------------------------------------------------------ building
    @classmethod
    def from_model(cls, model: Any) -> NarxWeights:
        """The weights of a fitted ``flexmpc.ident.NarxNet`` (or anything with its attributes).

        Parameters
        ----------
        model : NarxNet or NarxWeights
            Needs ``w1_``, ``b1_``, ``w2_``, ``b2_``, ``scaler_`` (``u_min_``, ``u_max_``,
            ``y_min_``, ``y_max_``) and ``n_y``, ``n_u`` (or ``config.n_y``, ``config.n_u``);
            ``sample_period_s`` is taken when present.
        """
        if isinstance(model, NarxWeights):
            return model
        if model is None:
            raise InputError("this controller needs model, an identified network", param="model")
        missing = [a for a in ("w1_", "b1_", "w2_", "b2_", "scaler_") if not hasattr(model, a)]
        if missing:
            raise InputError(
                f"model {type(model).__name__} is not fitted or lacks {', '.join(missing)}"
            )
        cfg = getattr(model, "config", None)
        n_y = getattr(model, "n_y", None) or getattr(cfg, "n_y", None)
        n_u = getattr(model, "n_u", None) or getattr(cfg, "n_u", None)
        sc = model.scaler_
        return cls(
            w1=model.w1_, b1=model.b1_, w2=model.w2_, b2=model.b2_, n_y=int(n_y), n_u=int(n_u),
            u_min_V=sc.u_min_, u_max_V=sc.u_max_, y_min_N=sc.y_min_, y_max_N=sc.y_max_,
            sample_period_s=getattr(model, "sample_period_s", None),
        )

    # ----------------------------------------------------------------------------- scaling
    @property
    def hidden(self) -> int:
        """Number of hidden units."""
        return int(self.w1.shape[0])

    @property
    def u_gain(self) -> np.ndarray:
        """``d u_s / d u``, 1/V, shape (2,)."""
        return 2.0 / (self.u_max_V - self.u_min_V)

    @property
    def y_gain(self) -> np.ndarray:
        """``d y_s / d y``, 1/N, shape (2,)."""
        return 2.0 / (self.y_max_N - self.y_min_N)

    def scale_u(self, u_V: np.ndarray) -> np.ndarray:
        """Commands, V, shape (..., 2) to scaled units."""
        return (np.asarray(u_V, dtype=float) - self.u_min_V) * self.u_gain - 1.0

    def unscale_u(self, u_s: np.ndarray) -> np.ndarray:
        """Scaled commands, shape (..., 2), to V."""
        return (np.asarray(u_s, dtype=float) + 1.0) / self.u_gain + self.u_min_V

    def scale_y(self, y_N: np.ndarray) -> np.ndarray:
        """Forces, N, shape (..., 2), to scaled units."""
        return (np.asarray(y_N, dtype=float) - self.y_min_N) * self.y_gain - 1.0

    def unscale_y(self, y_s: np.ndarray) -> np.ndarray:
        """Scaled forces, shape (..., 2), to N."""
        return (np.asarray(y_s, dtype=float) + 1.0) / self.y_gain + self.y_min_N

    def predict_scaled(self, x_s: np.ndarray, b2: np.ndarray | None = None) -> np.ndarray:
        """One step of the network on scaled features ``x_s`` (shape (..., n_in))."""
        b = self.b2 if b2 is None else b2
        return np.tanh(np.asarray(x_s) @ self.w1.T + self.b1) @ self.w2.T + b

    @classmethod
    def random(cls, rng: np.random.Generator, *, hidden: int = 7, n_y: int = 2, n_u: int = 2,
               scale: float = 0.5) -> NarxWeights:
        """Random weights (for tests): a stable-ish network with the paper's sizes."""
        n_in = 2 * (n_y + n_u)
        w1 = rng.normal(0.0, scale, (hidden, n_in))
        return cls(
            w1=w1, b1=rng.normal(0.0, 0.3, hidden), w2=rng.normal(0.0, scale, (2, hidden)),
            b2=rng.normal(0.0, 0.1, 2), n_y=n_y, n_u=n_u,
            u_min_V=np.array([4.0, 0.5]), u_max_V=np.array([5.5, 1.5]),
            y_min_N=np.array([8.0, 8.0]), y_max_N=np.array([18.0, 18.0]),
        )
