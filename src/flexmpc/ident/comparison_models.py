"""The comparison models of paper Table I behind one small interface.

Every model has ``fit(u, y) -> self`` and one-step ``predict(u, y) -> (n - max_lag, 2)`` with
the same lags, feature vector and [-1, 1] scaling as :class:`~flexmpc.ident.NarxNet`, so they
are tested on the same samples.  Kernel models (GP, MSVR, SVR) are fitted on a seeded random
subset of the training record (``subset`` samples): exact kernel methods cost O(n**3) time and
O(n**2) memory, which for the 40,000 training samples would be ~13 GB for one kernel matrix.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from flexmpc.errors import InputError
from flexmpc.ident.features import lagged_features
from flexmpc.ident.msvr import msvr_fit, rbf_kernel
from flexmpc.ident.scaling import MinMaxScaler, as_signal

__all__ = [
    "LaggedModel",
    "ArxModel",
    "GpModel",
    "GmrModel",
    "MsvrModel",
    "SvrModel",
    "random_subset",
]


def random_subset(n: int, size: int, seed: int) -> np.ndarray:
    """``size`` distinct indices of ``range(n)`` drawn uniformly (seeded), sorted; all if
    ``size >= n``.

    Not an evenly strided subset: a stride close to a divisor of the 100-sample pulse period
    sees the same few phases of every pulse and misses the transients after each step.
    """
    if size >= n:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=size, replace=False))


class LaggedModel:
    """Base: scaling and NARX features shared with ``NarxNet``; subclasses map features to outputs.

    Parameters
    ----------
    n_y, n_u : int
        Output and input lags (paper: 2, 2).
    """
    name = "base"

    def __init__(self, n_y: int = 2, n_u: int = 2) -> None:
        for k, v in (("n_y", n_y), ("n_u", n_u)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"{k} must be a positive integer, got {v!r}")
        self.n_y, self.n_u = n_y, n_u
        self.max_lag = max(n_y, n_u)
        self.info_: dict[str, Any] = {}

    def _xy(self, u: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        u = as_signal("u", u, min_rows=self.max_lag + 1)
        y = as_signal("y", y, min_rows=self.max_lag + 1)
        if u.shape != y.shape:
            raise InputError(f"u and y must have the same shape, got {u.shape} and {y.shape}")
        ys = self.scaler_.scale_y(y)
        x = lagged_features(self.scaler_.scale_u(u), ys, self.n_y, self.n_u)
        return x, ys[self.max_lag :]

    def fit(self, u: np.ndarray, y: np.ndarray) -> LaggedModel:
        """Fit on commands ``u`` (n, 2) V and forces ``y`` (n, 2) N."""
        self.scaler_ = MinMaxScaler().fit(as_signal("u", u), as_signal("y", y))
        x, t = self._xy(u, y)
        self._fit_scaled(x, t)
        return self

    def predict(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One-step predictions, shape (n - max_lag, 2), N."""
        if not hasattr(self, "scaler_"):
            raise InputError(f"this {type(self).__name__} is not fitted; call fit(u, y) first")
        x, _ = self._xy(u, y)
        return self.scaler_.unscale_y(self._predict_scaled(x))

    def _fit_scaled(self, x: np.ndarray, t: np.ndarray) -> None:
        raise NotImplementedError

    def _predict_scaled(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class ArxModel(LaggedModel):
    """Linear ARX(n_y, n_u) with an offset, by least squares on all training samples."""
    name = "arx"

    def _fit_scaled(self, x: np.ndarray, t: np.ndarray) -> None:
        a = np.hstack([x, np.ones((x.shape[0], 1))])
        self.coef_, *_ = np.linalg.lstsq(a, t, rcond=None)

    def _predict_scaled(self, x: np.ndarray) -> np.ndarray:
        return x @ self.coef_[:-1] + self.coef_[-1]


class GpModel(LaggedModel):
    """Gaussian process regression (scikit-learn), anisotropic RBF plus white noise.

    Hyperparameters maximise the marginal likelihood on ``tune_subset`` samples; the posterior
    then conditions on ``subset`` samples with those hyperparameters (seeded random subsets of
    the training record, the smaller inside the larger).  One kernel is shared by the two outputs.

    Parameters
    ----------
    subset : int
        Training samples the GP conditions on.
    tune_subset : int
        Samples of the hyperparameter search.
    seed : int
    """
    name = "gp"

    def __init__(self, n_y: int = 2, n_u: int = 2, *, subset: int = 2000, tune_subset: int = 600,
                 seed: int = 0) -> None:
        super().__init__(n_y, n_u)
        if subset < 10 or tune_subset < 10:
            raise InputError(f"subset and tune_subset must be >= 10, got {subset}, {tune_subset}")
        self.subset, self.tune_subset, self.seed = int(subset), int(tune_subset), int(seed)

    def _fit_scaled(self, x: np.ndarray, t: np.ndarray) -> None:
        # lazy: scikit-learn is slow to import; only this comparison model needs it
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import (
            RBF,
            ConstantKernel,
            WhiteKernel,
        )

        kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(
            np.ones(x.shape[1]), (1e-2, 1e3)
        ) + WhiteKernel(1e-4, (1e-8, 1e-1))
        idx = random_subset(x.shape[0], self.subset, self.seed)
        tune = idx[random_subset(idx.size, min(self.tune_subset, idx.size), self.seed + 1)]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            gp = GaussianProcessRegressor(kernel, normalize_y=True, random_state=self.seed)
            gp.fit(x[tune], t[tune])
            self.gp_ = GaussianProcessRegressor(gp.kernel_, optimizer=None, normalize_y=True)
            self.gp_.fit(x[idx], t[idx])
        self.info_ = {
            "subset": int(idx.size),
            "tune_subset": int(tune.size),
            "kernel": str(gp.kernel_),
            "warnings": [str(w.message) for w in caught],
        }

    def _predict_scaled(self, x: np.ndarray) -> np.ndarray:
        return self.gp_.predict(x)


class GmrModel(LaggedModel):
    """Gaussian mixture regression (the ``gmr`` package): a GMM of the joint [x, y], and the
    conditional mean of y given x.

    Parameters
    ----------
    n_components : int
        Mixture components.
    subset : int or None
        Training samples for EM (None: all).
    seed : int
    """
    name = "gmr"

    def __init__(self, n_y: int = 2, n_u: int = 2, *, n_components: int = 12,
                 subset: int | None = 10_000, seed: int = 0) -> None:
        super().__init__(n_y, n_u)
        if n_components < 1:
            raise InputError(f"n_components must be >= 1, got {n_components}")
        self.n_components, self.subset, self.seed = int(n_components), subset, int(seed)

    def _fit_scaled(self, x: np.ndarray, t: np.ndarray) -> None:
        # lazy: gmr imports scikit-learn; only this comparison model needs it
        from gmr import GMM

        idx = random_subset(x.shape[0], self.subset or x.shape[0], self.seed)
        z = np.hstack([x[idx], t[idx]])
        self.gmm_ = GMM(n_components=self.n_components, random_state=self.seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            self.gmm_.from_samples(z, init_params="kmeans++", n_iter=100)
        self.n_in_ = x.shape[1]
        self.info_ = {"n_components": self.n_components, "samples": int(idx.size)}

    def _predict_scaled(self, x: np.ndarray) -> np.ndarray:
        return self.gmm_.predict(np.arange(self.n_in_), x)


class _RbfSubsetModel(LaggedModel):
    """The settings MSVR and SVR share: an RBF kernel on a seeded training subset, a loss
    penalty and an insensitivity radius (each class documents them)."""

    def __init__(self, n_y: int = 2, n_u: int = 2, *, subset: int = 2000, c: float = 1e4,
                 eps: float = 0.005, sigma: float = 12.0, seed: int = 0) -> None:
        super().__init__(n_y, n_u)
        self.subset, self.c, self.eps, self.sigma = int(subset), float(c), float(eps), float(sigma)
        self.seed = int(seed)


class MsvrModel(_RbfSubsetModel):
    """Multi-output SVR (one epsilon-insensitive loss on the error norm, IRLS), RBF kernel.

    Parameters
    ----------
    subset : int
        Training samples (a seeded random subset).
    c : float
        Loss penalty.
    eps : float
        Insensitivity radius, scaled force units.
    sigma : float
        RBF width, scaled feature units.
    seed : int
        Seed of the subset.
    """
    name = "msvr"

    def _fit_scaled(self, x: np.ndarray, t: np.ndarray) -> None:
        idx = random_subset(x.shape[0], self.subset, self.seed)
        self.x_ = x[idx]
        self.offset_ = t[idx].mean(axis=0)
        k = rbf_kernel(self.x_, self.x_, self.sigma)
        res = msvr_fit(k, t[idx] - self.offset_, c=self.c, eps=self.eps)
        self.beta_ = res.beta
        self.info_ = {
            "subset": int(idx.size), "c": self.c, "eps": self.eps, "sigma": self.sigma,
            "n_support": res.n_support, "iterations": res.iterations,
        }

    def _predict_scaled(self, x: np.ndarray) -> np.ndarray:
        return rbf_kernel(x, self.x_, self.sigma) @ self.beta_ + self.offset_


class SvrModel(_RbfSubsetModel):
    """scikit-learn's epsilon-SVR, one per output (not a multi-output loss), RBF kernel."""
    name = "svr"

    def _fit_scaled(self, x: np.ndarray, t: np.ndarray) -> None:
        # lazy: scikit-learn is slow to import; only this comparison model needs it
        from sklearn.svm import SVR

        idx = random_subset(x.shape[0], self.subset, self.seed)
        gamma = 1.0 / (2.0 * self.sigma**2)
        self.svrs_ = [
            SVR(kernel="rbf", C=self.c, epsilon=self.eps, gamma=gamma).fit(x[idx], t[idx, o])
            for o in range(2)
        ]
        self.info_ = {"subset": int(idx.size), "c": self.c, "eps": self.eps, "sigma": self.sigma}

    def _predict_scaled(self, x: np.ndarray) -> np.ndarray:
        return np.column_stack([s.predict(x) for s in self.svrs_])
