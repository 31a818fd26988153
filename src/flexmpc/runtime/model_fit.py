"""Does the model fit this machine?  The checks before the controller is handed the roller.

* The model's sample period (recorded at identification) against the loop's: a mismatch is
  refused before the run starts (:func:`check_model_period`).
* Its one-step prediction error over the first second of contact (both ends touched, readings
  inside the force range the model was fitted on) against the one-step test RMSE recorded at
  identification: more than ``max_ratio`` times that (and more than ``floor_N``) is refused, with
  both figures (:class:`ModelFitCheck`; the supervisor holds the approach until it has the data).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexmpc.errors import InputError

__all__ = ["ModelFitCheck", "check_model_period", "recorded_one_step_rmse_N"]


def check_model_period(model: Any, period_s: float, option: str = "--model") -> None:
    """Refuse a model identified at another sample period than the loop's ``period_s``.

    Raises
    ------
    InputError
        With both periods.
    """
    meta = getattr(model, "metadata_", {}) or {}
    ts = meta.get("sample_period_s")
    if ts is None:
        return
    ts = float(ts)
    if not math.isclose(ts, float(period_s), rel_tol=0.01):
        raise InputError(
            f"{option}: the model was identified at a {ts * 1e3:g} ms sample period, the machine's "
            f"loop runs at {period_s * 1e3:g} ms; identify at the loop's period"
        )


def recorded_one_step_rmse_N(model: Any) -> float | None:
    """The mean one-step test RMSE recorded at identification, N (``None`` if not recorded)."""
    meta = getattr(model, "metadata_", {}) or {}
    try:
        return float(meta["metrics"]["one_step_rmse_N"]["mean"])
    except (KeyError, TypeError, ValueError):
        return None


@dataclass(frozen=True)
class ModelFitCheck:
    """The one-step fit of ``model`` on the first contact data.

    Attributes
    ----------
    model : NarxNet
        Has ``predict(u, y)``, ``max_lag`` and ``scaler_`` (the fitted force range).
    recorded_rmse_N : float
        One-step test RMSE at identification, N.
    period_s : float
        Loop period, s.
    window_s : float
        Contact data needed, s.
    max_ratio : float
        Largest one-step RMSE accepted, as a multiple of ``recorded_rmse_N``.
    floor_N : float
        ... but never below this, N (the load cells' noise and quantisation).
    range_margin : float
        Readings within the fitted force range widened by this share of it count.
    """

    model: Any
    recorded_rmse_N: float
    period_s: float
    window_s: float = 1.0
    max_ratio: float = 3.0
    floor_N: float = 0.1
    range_margin: float = 0.1

    @classmethod
    def for_model(cls, model: Any, period_s: float, **kw) -> ModelFitCheck | None:
        """The check of ``model`` (``None`` where it records no accuracy to check against)."""
        rec = recorded_one_step_rmse_N(model)
        if rec is None or not hasattr(model, "predict"):
            return None
        return cls(model, rec, float(period_s), **kw)

    @property
    def samples(self) -> int:
        """Readings needed."""
        return max(10, int(round(self.window_s / self.period_s)))

    def evaluate(self, y_N: np.ndarray, u_V: np.ndarray) -> dict | None:
        """The verdict on rows ``(y(k), u(k))`` of the contact so far (oldest first).

        Returns
        -------
        dict or None
            ``None`` while fewer than :attr:`samples` readings inside the model's force range are
            there; else ``one_step_rmse_N``, ``recorded_one_step_rmse_N``, ``limit_N``,
            ``samples``, ``fits`` (bool).
        """
        y = np.asarray(y_N, dtype=float)
        u = np.asarray(u_V, dtype=float)
        lag = int(self.model.max_lag)
        if y.shape[0] <= lag + 1:
            return None
        sc = self.model.scaler_
        lo, hi = np.asarray(sc.y_min_, dtype=float), np.asarray(sc.y_max_, dtype=float)
        pad = self.range_margin * (hi - lo)
        lo, hi = lo - pad, hi + pad
        inside = np.all((y >= lo) & (y <= hi), axis=1)
        pred = self.model.predict(u, y)  # predictions of rows lag .. n-1
        ok = inside[lag:].copy()
        for j in range(1, lag + 1):
            ok &= inside[lag - j: y.shape[0] - j]
        if ok.sum() < self.samples:
            return None
        err = (y[lag:] - pred)[ok]
        rmse = float(np.sqrt(np.mean(err**2)))
        limit = max(self.max_ratio * self.recorded_rmse_N, self.floor_N)
        return {"one_step_rmse_N": rmse, "recorded_one_step_rmse_N": self.recorded_rmse_N,
                "limit_N": limit, "samples": int(ok.sum()), "fits": bool(rmse <= limit)}
