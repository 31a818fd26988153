"""``NarxNet``: the paper's NARX network (eq. 2), trained by Levenberg-Marquardt."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from flexmpc.errors import InputError
from flexmpc.ident import network as nw
from flexmpc.ident.config import NarxConfig
from flexmpc.ident.features import lagged_features
from flexmpc.ident.lm import LMResult, levenberg_marquardt, normal_equations_from_jacobian
from flexmpc.ident.model_io import read_narx, save_narx
from flexmpc.ident.scaling import MinMaxScaler, as_signal
from flexmpc.narx.rollout import free_run

__all__ = ["NarxNet"]

#: ``callback(stage, restart, iteration, cost, val_cost_or_None, mu)`` during training.
FitCallback = Callable[[str, int, int, float, float | None, float], None]


def _of_config(name: str, doc: str) -> property:
    """A read-only property of :class:`NarxNet` that is ``config.<name>`` (an int)."""
    return property(lambda self: getattr(self.config, name), doc=doc)


class NarxNet:
    """NARX network ``y_s(k) = w2 tanh(w1 x(k) + b1) + b2`` (paper eqs. 1-2).

    The feature vector in scaled units is
    ``x(k) = [y(k-1), ..., y(k-n_y), u(k-1), ..., u(k-n_u)]``, each entry a 2-vector
    (inner, outer), so for the paper's lags ``x[0:2] = y(k-1)``, ``x[2:4] = y(k-2)``,
    ``x[4:6] = u(k-1)``, ``x[6:8] = u(k-2)``.  Signals are ``u`` (commands, V) and ``y``
    (forces, N); ``u(k)`` is the command applied after ``y(k)`` was measured.

    Parameters
    ----------
    config : NarxConfig, optional
        Lags, hidden size and training settings (defaults: the paper's 2, 2, 7).

    Attributes
    ----------
    w1_ : ndarray, shape (hidden, n_in)
    b1_ : ndarray, shape (hidden,)
    w2_ : ndarray, shape (2, hidden)
    b2_ : ndarray, shape (2,)
        Weights and biases, scaled units.
    scaler_ : MinMaxScaler
        The [-1, 1] scaling, fitted on the data given to :meth:`fit`.
    fit_info_ : dict
        Training summary (restarts, iterations, costs, stop reasons, times).

    Examples
    --------
    >>> net = NarxNet(NarxConfig(max_iter=20, restarts=1)).fit(u_V, y_N)   # doctest: +SKIP
    >>> y_next = net.predict(u_V, y_N)                                      # doctest: +SKIP
    """
    def __init__(self, config: NarxConfig | None = None) -> None:
        if config is None:
            config = NarxConfig()
        if not isinstance(config, NarxConfig):
            raise InputError(f"config must be a NarxConfig, got {type(config).__name__}")
        self.config = config
        self.metadata_: dict[str, Any] = {}

    # ---------------------------------------------------------------------------- properties
    n_y = _of_config("n_y", "Output lags.")
    n_u = _of_config("n_u", "Input lags.")
    hidden = _of_config("hidden", "Hidden nodes.")
    max_lag = _of_config("max_lag", "``max(n_y, n_u)``.")
    n_in = _of_config("n_in", "Feature length ``2 n_y + 2 n_u``.")

    @property
    def sample_period_s(self) -> float | None:
        """The sample period of the data the network was identified on, s (from the model file's
        ``sample_period_s``; ``None`` where it was not recorded)."""
        v = self.metadata_.get("sample_period_s")
        return None if v is None else float(v)

    @property
    def weights_(self) -> nw.Weights:
        """``(w1_, b1_, w2_, b2_)``."""
        self._check_fitted()
        return self.w1_, self.b1_, self.w2_, self.b2_

    @property
    def theta_(self) -> np.ndarray:
        """The weight vector (see :mod:`flexmpc.ident.network`), shape (n_weights,)."""
        return nw.pack(*self.weights_)

    def _check_fitted(self) -> None:
        if not hasattr(self, "w1_"):
            raise InputError("this NarxNet is not fitted; call fit(u, y) or NarxNet.load(path)")

    def _set_theta(self, theta: np.ndarray) -> None:
        w1, b1, w2, b2 = nw.unpack(np.array(theta, dtype=float), self.hidden, self.n_in)
        self.w1_, self.b1_, self.w2_, self.b2_ = w1.copy(), b1.copy(), w2.copy(), b2.copy()

    # ------------------------------------------------------------------------------ scaling
    def scale_u(self, u: np.ndarray) -> np.ndarray:
        """Commands (..., 2) V to scaled units."""
        self._check_scaler()
        return self.scaler_.scale_u(u)

    def scale_y(self, y: np.ndarray) -> np.ndarray:
        """Forces (..., 2) N to scaled units."""
        self._check_scaler()
        return self.scaler_.scale_y(y)

    def unscale_y(self, ys: np.ndarray) -> np.ndarray:
        """Scaled forces (..., 2) to N."""
        self._check_scaler()
        return self.scaler_.unscale_y(ys)

    def _check_scaler(self) -> None:
        if not hasattr(self, "scaler_"):
            raise InputError("this NarxNet is not fitted; call fit(u, y) or NarxNet.load(path)")

    def features(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Scaled feature vectors of a record.

        Parameters
        ----------
        u : ndarray, shape (n, 2)
            Commands, V.
        y : ndarray, shape (n, 2)
            Forces, N.

        Returns
        -------
        ndarray, shape (n - max_lag, n_in)
        """
        u, y = self._check_record(u, y)
        return lagged_features(self.scale_u(u), self.scale_y(y), self.n_y, self.n_u)

    # ------------------------------------------------------------------------------ network
    def output_scaled(self, x_scaled: np.ndarray) -> np.ndarray:
        """Network output for scaled features.

        Parameters
        ----------
        x_scaled : ndarray, shape (n_in,) or (m, n_in)

        Returns
        -------
        ndarray, shape (2,) or (m, 2)
            Scaled outputs.
        """
        return self._on_features(lambda w, x: nw.forward(w, x)[0], x_scaled)

    # The docstrings of jacobian_inputs and jacobian_weights are alike in shape (the same
    # argument, another derivative); the work is shared by _on_features.
    def jacobian_inputs(self, x_scaled: np.ndarray) -> np.ndarray:
        """Derivative of the scaled outputs with respect to the scaled features.

        Parameters
        ----------
        x_scaled : ndarray, shape (n_in,) or (m, n_in)

        Returns
        -------
        ndarray, shape (2, n_in) or (m, 2, n_in)
            ``w2 diag(1 - tanh(w1 x + b1)**2) w1``.
        """
        return self._on_features(nw.jacobian_inputs, x_scaled)

    def jacobian_weights(self, x_scaled: np.ndarray) -> np.ndarray:
        """Derivative of the scaled outputs with respect to the weight vector :attr:`theta_`.

        Parameters
        ----------
        x_scaled : ndarray, shape (n_in,) or (m, n_in)

        Returns
        -------
        ndarray, shape (2, n_weights) or (m, 2, n_weights)
        """
        return self._on_features(nw.jacobian_weights, x_scaled)

    def _on_features(self, fn: Callable[[nw.Weights, np.ndarray], np.ndarray],
                     x_scaled: np.ndarray) -> np.ndarray:
        """``fn(weights, x)`` at scaled features ``x_scaled``, shape (n_in,) or (m, n_in): one
        result for one row, a batch for a batch."""
        x, single = self._as_features(x_scaled)
        out = fn(self.weights_, x)
        return out[0] if single else out

    def _as_features(self, x_scaled: np.ndarray) -> tuple[np.ndarray, bool]:
        self._check_fitted()
        x = np.asarray(x_scaled, dtype=float)
        single = x.ndim == 1
        x = np.atleast_2d(x)
        if x.ndim != 2 or x.shape[1] != self.n_in:
            raise InputError(
                f"x_scaled must have shape ({self.n_in},) or (m, {self.n_in}), got "
                f"{np.shape(x_scaled)}"
            )
        if not np.all(np.isfinite(x)):
            raise InputError("x_scaled must be finite")
        return x, single

    # ------------------------------------------------------------------------------ predict
    def _check_record(self, u: object, y: object) -> tuple[np.ndarray, np.ndarray]:
        u = as_signal("u", u, min_rows=self.max_lag + 1)
        y = as_signal("y", y, min_rows=self.max_lag + 1)
        if u.shape != y.shape:
            raise InputError(f"u and y must have the same shape, got {u.shape} and {y.shape}")
        return u, y

    def predict(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One-step-ahead predictions from measured outputs.

        Parameters
        ----------
        u : ndarray, shape (n, 2)
            Commands, V.
        y : ndarray, shape (n, 2)
            Measured forces, N.

        Returns
        -------
        ndarray, shape (n - max_lag, 2)
            Predicted forces of samples ``max_lag ... n - 1``, N.
        """
        self._check_fitted()
        x = self.features(u, y)
        ys, _ = nw.forward(self.weights_, x)
        return self.unscale_y(ys)

    def predict_horizon(self, u: np.ndarray, y: np.ndarray, horizon_steps: int) -> np.ndarray:
        """Multi-step predictions from every start, outputs fed back within each window.

        Parameters
        ----------
        u : ndarray, shape (n, 2)
            Commands, V.
        y : ndarray, shape (n, 2)
            Measured forces, N (only those before each window's start are used).
        horizon_steps : int
            Steps per window.

        Returns
        -------
        ndarray, shape (n - max_lag - horizon_steps + 1, horizon_steps, 2)
            ``out[i, j]`` predicts sample ``max_lag + i + j`` from data before ``max_lag + i``, N.
        """
        self._check_fitted()
        if isinstance(horizon_steps, bool) or not isinstance(horizon_steps, (int, np.integer)):
            raise InputError(f"horizon_steps must be a positive integer, got {horizon_steps!r}")
        u, y = self._check_record(u, y)
        n = u.shape[0]
        if not 1 <= horizon_steps <= n - self.max_lag:
            raise InputError(
                f"horizon_steps must be in [1, {n - self.max_lag}] for {n} samples, "
                f"got {horizon_steps}"
            )
        starts = np.arange(self.max_lag, n - horizon_steps + 1)
        yhat, _ = nw.horizon_rollout(
            self.weights_, self.scale_u(u), self.scale_y(y), starts, int(horizon_steps),
            self.n_y, self.n_u,
        )
        return self.unscale_y(yhat)

    def simulate(self, u: np.ndarray, y0: np.ndarray) -> np.ndarray:
        """Free-run simulation: outputs fed back from the first ``max_lag`` measured ones (the
        NARX rollout of :mod:`flexmpc.narx`, the one the controllers predict with).

        Parameters
        ----------
        u : ndarray, shape (n, 2)
            Commands, V.
        y0 : ndarray, shape (max_lag, 2)
            Measured forces of samples ``0 ... max_lag - 1``, N.

        Returns
        -------
        ndarray, shape (n, 2)
            ``y0`` followed by the simulated forces of samples ``max_lag ... n - 1``, N.
        """
        self._check_fitted()
        u = as_signal("u", u, min_rows=self.max_lag)
        y0 = as_signal("y0", y0)
        if y0.shape[0] != self.max_lag:
            raise InputError(f"y0 must have shape ({self.max_lag}, 2), got {y0.shape}")
        ys = free_run(*self.weights_, self.scale_y(y0), self.scale_u(u), self.n_u)
        out = np.vstack([y0, self.unscale_y(ys)])
        return out

    # ---------------------------------------------------------------------------------- fit
    def fit(
        self, u: np.ndarray, y: np.ndarray, *, callback: FitCallback | None = None
    ) -> NarxNet:
        """Fit scaling and weights to a record by Levenberg-Marquardt.

        The last ``config.val_fraction`` of the record (chronologically) is the validation
        split for early stopping; ``config.restarts`` seeded initialisations are trained and the
        one with the lowest validation cost is kept.  With ``config.training == "multi_step"``
        the kept weights are then refined on the ``horizon_steps``-step prediction error.

        Parameters
        ----------
        u : ndarray, shape (n, 2)
            Commands, V.
        y : ndarray, shape (n, 2)
            Measured forces, N.
        callback : callable, optional
            ``callback(stage, restart, iteration, cost, val_cost, mu)`` after each LM iteration;
            ``stage`` is ``"one_step"`` or ``"multi_step"``.

        Returns
        -------
        NarxNet
            ``self``.
        """
        cfg = self.config
        min_rows = max(20, 4 * (cfg.max_lag + cfg.horizon_steps))
        u = as_signal("u", u, min_rows=min_rows)
        y = as_signal("y", y, min_rows=min_rows)
        if u.shape != y.shape:
            raise InputError(f"u and y must have the same shape, got {u.shape} and {y.shape}")
        t_start = time.perf_counter()
        n = u.shape[0]
        n_val = int(round(cfg.val_fraction * n))
        n_est = n - n_val
        self.scaler_ = MinMaxScaler().fit(u, y)
        us, ys = self.scaler_.scale_u(u), self.scaler_.scale_y(y)
        x = lagged_features(us, ys, cfg.n_y, cfg.n_u)
        t = ys[cfg.max_lag :]
        n_est_rows = n_est - cfg.max_lag
        x_est, t_est = x[:n_est_rows], t[:n_est_rows]
        x_val, t_val = x[n_est_rows:], t[n_est_rows:]
        hidden, n_in = cfg.hidden, cfg.n_in

        def res(theta: np.ndarray) -> np.ndarray:
            yh, _ = nw.forward(nw.unpack(theta, hidden, n_in), x_est)
            return (yh - t_est).ravel()

        gram_dtype = np.float32 if cfg.gram_float32 else np.float64

        def normal_eq(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return nw.normal_equations(
                nw.unpack(theta, hidden, n_in), x_est, t_est, gram_dtype=gram_dtype
            )

        val = None
        if n_val > 0:

            def val(theta: np.ndarray) -> float:
                yh, _ = nw.forward(nw.unpack(theta, hidden, n_in), x_val)
                e = yh - t_val
                return float(np.sum(e * e))

        runs: list[LMResult] = []
        seeds = np.random.SeedSequence(cfg.seed).spawn(cfg.restarts)
        for r in range(cfg.restarts):
            theta0 = nw.init_weights(hidden, n_in, np.random.default_rng(seeds[r]))
            cb = None
            if callback is not None:

                def cb(it: int, c: float, v: float | None, mu: float, _r: int = r) -> None:
                    callback("one_step", _r, it, c, v, mu)

            with threadpool_limits(limits=cfg.blas_threads, user_api="blas"):
                run = levenberg_marquardt(
                    normal_eq, res, theta0, val_cost=val, max_iter=cfg.max_iter,
                    mu_init=cfg.mu_init, mu_dec=cfg.mu_dec, mu_inc=cfg.mu_inc,
                    mu_max=cfg.mu_max, min_grad=cfg.min_grad, max_fail=cfg.max_fail, callback=cb,
                )
            runs.append(run)
        scores = [rr.val_cost if rr.val_cost is not None else rr.cost for rr in runs]
        best = int(np.argmin(scores))
        theta = runs[best].theta
        info: dict[str, Any] = {
            "training": cfg.training,
            "n_samples": int(n),
            "n_estimation": int(n_est),
            "n_validation": int(n_val),
            "restarts": [
                {
                    "cost": rr.cost,
                    "val_cost": rr.val_cost,
                    "iterations": rr.iterations,
                    "stop_reason": rr.stop_reason,
                    "time_s": rr.time_s,
                }
                for rr in runs
            ],
            "best_restart": best,
        }
        if cfg.training == "multi_step":
            with threadpool_limits(limits=cfg.blas_threads, user_api="blas"):
                ms = self._fit_multi_step(us, ys, n_est, theta, callback)
            theta = ms.theta
            info["multi_step"] = {
                "horizon_steps": cfg.horizon_steps,
                "horizon_stride": cfg.horizon_stride,
                "cost": ms.cost,
                "val_cost": ms.val_cost,
                "iterations": ms.iterations,
                "stop_reason": ms.stop_reason,
                "time_s": ms.time_s,
            }
        self._set_theta(theta)
        info["fit_time_s"] = time.perf_counter() - t_start
        self.fit_info_ = info
        return self

    def _fit_multi_step(
        self,
        us: np.ndarray,
        ys: np.ndarray,
        n_est: int,
        theta0: np.ndarray,
        callback: FitCallback | None,
    ) -> LMResult:
        """LM on the stacked ``horizon_steps``-step errors (outputs fed back), from ``theta0``."""
        cfg = self.config
        horizon, lag, hidden, n_in = cfg.horizon_steps, cfg.max_lag, cfg.hidden, cfg.n_in
        n = us.shape[0]
        starts_est = np.arange(lag, n_est - horizon + 1, cfg.horizon_stride)
        starts_val = np.arange(max(lag, n_est), n - horizon + 1, cfg.horizon_stride)
        idx_est = starts_est[:, None] + np.arange(horizon)
        t_est = ys[idx_est]

        def res(theta: np.ndarray) -> np.ndarray:
            yh, _ = nw.horizon_rollout(
                nw.unpack(theta, hidden, n_in), us, ys, starts_est, horizon, cfg.n_y, cfg.n_u
            )
            return (yh - t_est).ravel()

        def res_jac(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            yh, jac = nw.horizon_rollout(
                nw.unpack(theta, hidden, n_in), us, ys, starts_est, horizon, cfg.n_y, cfg.n_u,
                with_jacobian=True,
            )
            assert jac is not None
            return (yh - t_est).ravel(), jac.reshape(-1, jac.shape[-1])

        val = None
        if starts_val.size > 0:
            t_val = ys[starts_val[:, None] + np.arange(horizon)]

            def val(theta: np.ndarray) -> float:
                yh, _ = nw.horizon_rollout(
                    nw.unpack(theta, hidden, n_in), us, ys, starts_val, horizon, cfg.n_y, cfg.n_u
                )
                e = yh - t_val
                return float(np.sum(e * e))

        cb = None
        if callback is not None:

            def cb(it: int, c: float, v: float | None, mu: float) -> None:
                callback("multi_step", 0, it, c, v, mu)

        return levenberg_marquardt(
            normal_equations_from_jacobian(res_jac), res, theta0, val_cost=val, max_iter=cfg.multi_step_max_iter,
            mu_init=cfg.mu_init, mu_dec=cfg.mu_dec, mu_inc=cfg.mu_inc, mu_max=cfg.mu_max,
            min_grad=cfg.min_grad, max_fail=cfg.max_fail, callback=cb,
        )

    # -------------------------------------------------------------------------------- files
    def save(self, path: str | Path, *, metadata: dict[str, Any] | None = None) -> Path:
        """Write the model to ``path`` (``.npz``, no pickle), atomically.

        Parameters
        ----------
        path : path ending in ``.npz``
        metadata : dict, optional
            Extra JSON-ready entries (training-data hash, plant parameters, metrics); merged
            over :attr:`metadata_`.

        Returns
        -------
        Path
        """
        return save_narx(self, path, metadata=metadata)

    @classmethod
    def load(cls, path: str | Path) -> NarxNet:
        """Read a model written by :meth:`save`, validating everything.

        Raises
        ------
        InputError
            If the file is missing, truncated, tampered with, holds pickled objects or arrays of
            the wrong shape, dtype or version.
        """
        config, weights, scaler, metadata = read_narx(path)
        return cls.from_weights(config, weights, scaler, metadata=metadata)

    @classmethod
    def from_weights(
        cls,
        config: NarxConfig,
        weights: nw.Weights,
        scaler: MinMaxScaler,
        metadata: dict[str, Any] | None = None,
    ) -> NarxNet:
        """A fitted network from given weights (scaled units) and scaling."""
        net = cls(config)
        w1, b1, w2, b2 = (np.asarray(a, dtype=float) for a in weights)
        shapes = {
            "w1": (w1.shape, (config.hidden, config.n_in)),
            "b1": (b1.shape, (config.hidden,)),
            "w2": (w2.shape, (2, config.hidden)),
            "b2": (b2.shape, (2,)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise InputError(f"{name} must have shape {want}, got {got}")
        net._set_theta(nw.pack(w1, b1, w2, b2))
        net.scaler_ = scaler
        net.metadata_ = dict(metadata or {})
        return net
