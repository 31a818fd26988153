"""Lagged feature vectors of the NARX model (paper eq. 1)."""

from __future__ import annotations

import numpy as np

__all__ = ["lagged_features"]


def lagged_features(us: np.ndarray, ys: np.ndarray, n_y: int, n_u: int) -> np.ndarray:
    """Feature vectors ``x(k) = [y(k-1), ..., y(k-n_y), u(k-1), ..., u(k-n_u)]``.

    Parameters
    ----------
    us : ndarray, shape (n, 2)
        Commands (scaled or not); ``u(k)`` is applied after ``y(k)`` is measured.
    ys : ndarray, shape (n, 2)
        Outputs (scaled or not).
    n_y, n_u : int
        Output and input lags.

    Returns
    -------
    ndarray, shape (n - max(n_y, n_u), 2 n_y + 2 n_u)
        Row ``i`` is the feature vector of sample ``k = max_lag + i``.
    """
    lag = max(n_y, n_u)
    n = ys.shape[0]
    cols = [ys[lag - j : n - j] for j in range(1, n_y + 1)]
    cols += [us[lag - j : n - j] for j in range(1, n_u + 1)]
    return np.concatenate(cols, axis=1)
