"""The one-hidden-layer tanh network of paper eq. (2) as pure functions of a weight vector.

The weight vector ``theta`` holds, in order, ``w1`` (hidden, n_in) row-major, ``b1`` (hidden,),
``w2`` (2, hidden) row-major and ``b2`` (2,).  Everything here is in scaled units.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "Weights",
    "pack",
    "unpack",
    "forward",
    "jacobian_weights",
    "jacobian_inputs",
    "init_weights",
    "horizon_rollout",
]

Weights = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def pack(w1: np.ndarray, b1: np.ndarray, w2: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """The weight vector, shape (hidden (n_in + 1) + 2 (hidden + 1),)."""
    return np.concatenate([w1.ravel(), b1.ravel(), w2.ravel(), b2.ravel()])


def unpack(theta: np.ndarray, hidden: int, n_in: int) -> Weights:
    """``(w1 (hidden, n_in), b1 (hidden,), w2 (2, hidden), b2 (2,))`` views of ``theta``."""
    a = hidden * n_in
    w1 = theta[:a].reshape(hidden, n_in)
    b1 = theta[a : a + hidden]
    w2 = theta[a + hidden : a + 3 * hidden].reshape(2, hidden)
    b2 = theta[a + 3 * hidden : a + 3 * hidden + 2]
    return w1, b1, w2, b2


def forward(weights: Weights, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outputs and hidden activations.

    Parameters
    ----------
    weights : (w1, b1, w2, b2)
    x : ndarray, shape (m, n_in)
        Scaled feature vectors.

    Returns
    -------
    y : ndarray, shape (m, 2)
        Scaled outputs ``w2 tanh(w1 x + b1) + b2``.
    h : ndarray, shape (m, hidden)
        Hidden activations.
    """
    w1, b1, w2, b2 = weights
    h = np.tanh(x @ w1.T + b1)
    return h @ w2.T + b2, h


def jacobian_weights(weights: Weights, x: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
    """Derivatives of the scaled outputs with respect to the weight vector.

    Parameters
    ----------
    weights : (w1, b1, w2, b2)
    x : ndarray, shape (m, n_in)
        Scaled feature vectors.
    h : ndarray, shape (m, hidden), optional
        Hidden activations at ``x`` if already known.

    Returns
    -------
    ndarray, shape (m, 2, n_weights)
        ``J[i, o, p] = d y_o(x_i) / d theta_p``.
    """
    w1, _, w2, _ = weights
    hidden, n_in = w1.shape
    if h is None:
        _, h = forward(weights, x)
    m = x.shape[0]
    a = hidden * n_in
    n_w = a + 3 * hidden + 2
    jac = np.zeros((m, 2, n_w))
    d = 1.0 - h * h
    for o in range(2):
        g = d * w2[o]
        jac[:, o, :a] = (g[:, :, None] * x[:, None, :]).reshape(m, a)
        jac[:, o, a : a + hidden] = g
        jac[:, o, a + hidden + o * hidden : a + hidden + (o + 1) * hidden] = h
        jac[:, o, a + 3 * hidden + o] = 1.0
    return jac


def jacobian_inputs(weights: Weights, x: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
    """Derivatives of the scaled outputs with respect to the scaled features.

    Parameters
    ----------
    weights : (w1, b1, w2, b2)
    x : ndarray, shape (m, n_in)
    h : ndarray, shape (m, hidden), optional

    Returns
    -------
    ndarray, shape (m, 2, n_in)
        ``w2 diag(1 - h**2) w1`` for each row of ``x``.
    """
    w1, _, w2, _ = weights
    if h is None:
        _, h = forward(weights, x)
    d = 1.0 - h * h
    return np.einsum("oj,mj,ji->moi", w2, d, w1, optimize=True)


def init_weights(hidden: int, n_in: int, rng: np.random.Generator) -> np.ndarray:
    """Initial weight vector: Nguyen-Widrow hidden layer (as MATLAB's ``initnw``), small output layer.

    Parameters
    ----------
    hidden, n_in : int
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (n_weights,)
    """
    beta = 0.7 * hidden ** (1.0 / n_in)
    w1 = rng.uniform(-1.0, 1.0, size=(hidden, n_in))
    w1 *= beta / np.linalg.norm(w1, axis=1, keepdims=True)
    b1 = rng.uniform(-beta, beta, size=hidden)
    w2 = rng.uniform(-0.5, 0.5, size=(2, hidden))
    b2 = np.zeros(2)
    return pack(w1, b1, w2, b2)


def horizon_rollout(
    weights: Weights,
    us: np.ndarray,
    ys: np.ndarray,
    starts: np.ndarray,
    horizon: int,
    n_y: int,
    n_u: int,
    *,
    with_jacobian: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Predictions over ``horizon`` steps from many starts, outputs fed back.

    Window ``i`` predicts samples ``starts[i] ... starts[i] + horizon - 1`` from the measured
    outputs before ``starts[i]`` and the commands.

    Parameters
    ----------
    weights : (w1, b1, w2, b2)
    us, ys : ndarray, shape (n, 2)
        Scaled commands and outputs.
    starts : ndarray of int, shape (m,)
        First predicted sample of each window; ``max(n_y, n_u) <= starts`` and
        ``starts + horizon <= n``.
    horizon : int
    n_y, n_u : int
    with_jacobian : bool
        Also propagate the sensitivities to the weights.

    Returns
    -------
    yhat : ndarray, shape (m, horizon, 2)
        Scaled predictions.
    jac : ndarray, shape (m, horizon, 2, n_weights) or None
        ``d yhat / d theta`` (total derivative through the fed-back predictions).
    """
    m = starts.shape[0]
    y_hist = [ys[starts - 1 - i] for i in range(n_y)]
    n_w = weights[0].size + weights[1].size + weights[2].size + weights[3].size
    s_hist: list[np.ndarray | None] = [None] * n_y
    yhat = np.empty((m, horizon, 2))
    jac = np.empty((m, horizon, 2, n_w)) if with_jacobian else None
    for j in range(horizon):
        k = starts + j
        x = np.concatenate(y_hist + [us[k - i] for i in range(1, n_u + 1)], axis=1)
        y, h = forward(weights, x)
        yhat[:, j] = y
        if with_jacobian:
            assert jac is not None
            sens = jacobian_weights(weights, x, h)
            jx = jacobian_inputs(weights, x, h)
            for i in range(n_y):
                si = s_hist[i]
                if si is not None:
                    sens += np.einsum("mab,mbp->map", jx[:, :, 2 * i : 2 * i + 2], si)
            jac[:, j] = sens
            s_hist = [sens] + s_hist[:-1]
        y_hist = [y] + y_hist[:-1]
    return yhat, jac


def _pair_index(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Upper-triangle pairs of ``range(n)`` and the symmetric map ``(i, j) -> pair``."""
    iu, ju = np.triu_indices(n)
    idx = np.empty((n, n), dtype=np.intp)
    idx[iu, ju] = np.arange(iu.size)
    idx[ju, iu] = np.arange(iu.size)
    return iu, ju, idx


def normal_equations(
    weights: Weights, x: np.ndarray, target: np.ndarray, *, gram_dtype: type = np.float64
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals and the Gauss-Newton normal equations of the one-step error, without forming J.

    With ``z = [x, 1]``, ``d = 1 - h**2`` and ``g_o = d * w2[o]``, the hidden-layer rows of the
    Jacobian are Kronecker products ``g_o (x) z``, so the hidden-layer block of ``J'J`` is
    ``sum_n C_n (x) z_n z_n'`` with ``C_n = diag(d_n) w2' w2 diag(d_n)``; it is computed from the
    unique products only (a few times cheaper than ``J'J`` from the full Jacobian).

    Parameters
    ----------
    weights : (w1, b1, w2, b2)
    x : ndarray, shape (m, n_in)
        Scaled features.
    target : ndarray, shape (m, 2)
        Scaled measured outputs.
    gram_dtype : numpy float type
        Precision of the products behind ``J'J`` (``np.float32`` is about three times faster;
        the residuals, ``J'r`` and the sums' result stay float64).

    Returns
    -------
    r : ndarray, shape (2 m,)
        Residuals ``(yhat - target).ravel()``.
    jtj : ndarray, shape (n_weights, n_weights)
    jtr : ndarray, shape (n_weights,)
        Equal to ``J.T @ J`` and ``J.T @ r`` for ``J = jacobian_weights(...).reshape(2 m, -1)``.
    """
    w1, _, w2, _ = weights
    hidden, n_in = w1.shape
    m = x.shape[0]
    yhat, h = forward(weights, x)
    res = yhat - target
    d = 1.0 - h * h
    z = np.empty((m, n_in + 1))
    z[:, :n_in] = x
    z[:, n_in] = 1.0
    hb = np.empty((m, hidden + 1))
    hb[:, :hidden] = h
    hb[:, hidden] = 1.0
    a = hidden * n_in
    n_w = a + 3 * hidden + 2
    nz = n_in + 1
    # positions in theta of the hidden-layer parameters in (j, i) order, i = n_in the bias
    first = np.empty((hidden, nz), dtype=np.intp)
    first[:, :n_in] = np.arange(a).reshape(hidden, n_in)
    first[:, n_in] = a + np.arange(hidden)
    first = first.ravel()
    second = [
        np.concatenate([a + hidden + o * hidden + np.arange(hidden), [a + 3 * hidden + o]])
        for o in range(2)
    ]
    jtj = np.zeros((n_w, n_w))
    jtr = np.zeros(n_w)
    # hidden-layer block from unique products
    mw = (w2.T @ w2).astype(gram_dtype)
    hi, hj, hidx = _pair_index(hidden)
    zi, zj, zidx = _pair_index(nz)
    dg, zg, hg = d.astype(gram_dtype), z.astype(gram_dtype), hb.astype(gram_dtype)
    kc = dg[:, hi] * dg[:, hj] * mw[hi, hj]
    zz = zg[:, zi] * zg[:, zj]
    u = (kc.T @ zz).astype(np.float64)
    f4 = u[hidx[:, :, None, None], zidx[None, None, :, :]]  # (j, j', i, i')
    f = f4.transpose(0, 2, 1, 3).reshape(hidden * nz, hidden * nz)
    jtj[np.ix_(first, first)] = f
    # cross blocks hidden layer / output layer, and output-layer blocks
    dz = (dg[:, :, None] * zg[:, None, :]).reshape(m, hidden * nz)
    cross = (dz.T @ hg).astype(np.float64).reshape(hidden, nz, hidden + 1)
    gram = hb.T @ hb
    for o in range(2):
        c_o = (w2[o][:, None, None] * cross).reshape(hidden * nz, hidden + 1)
        jtj[np.ix_(first, second[o])] = c_o
        jtj[np.ix_(second[o], first)] = c_o.T
        jtj[np.ix_(second[o], second[o])] = gram
        jtr[second[o]] = hb.T @ res[:, o]
    q = d * (res @ w2)
    jtr[first] = (q.T @ z).ravel()
    return res.ravel(), jtj, jtr
