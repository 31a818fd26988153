"""The network math: shapes, the feature layout, and analytic Jacobians against finite
differences and against each other."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.ident import network as nw
from flexmpc.ident.features import lagged_features


def _weights(rng, hidden=7, n_in=8):
    theta = rng.normal(scale=0.7, size=hidden * (n_in + 1) + 2 * (hidden + 1))
    return theta, nw.unpack(theta, hidden, n_in)


def test_pack_unpack_round_trip(rng):
    theta, (w1, b1, w2, b2) = _weights(rng)
    assert w1.shape == (7, 8) and b1.shape == (7,) and w2.shape == (2, 7) and b2.shape == (2,)
    assert theta.size == 79
    np.testing.assert_array_equal(nw.pack(w1, b1, w2, b2), theta)


def test_feature_layout_matches_the_paper():
    n = 6
    u = np.arange(n * 2, dtype=float).reshape(n, 2) + 100.0
    y = np.arange(n * 2, dtype=float).reshape(n, 2)
    x = lagged_features(u, y, 2, 2)
    assert x.shape == (n - 2, 8)
    k = 3  # row i = k - 2
    np.testing.assert_array_equal(x[k - 2, 0:2], y[k - 1])
    np.testing.assert_array_equal(x[k - 2, 2:4], y[k - 2])
    np.testing.assert_array_equal(x[k - 2, 4:6], u[k - 1])
    np.testing.assert_array_equal(x[k - 2, 6:8], u[k - 2])


def test_forward_is_equation_2(rng):
    _, (w1, b1, w2, b2) = _weights(rng)
    x = rng.uniform(-1, 1, size=(5, 8))
    y, _ = nw.forward((w1, b1, w2, b2), x)
    for i in range(5):
        np.testing.assert_allclose(y[i], w2 @ np.tanh(w1 @ x[i] + b1) + b2, rtol=1e-12, atol=1e-14)


def test_weight_jacobian_matches_finite_differences(rng):
    theta, w = _weights(rng)
    x = rng.uniform(-1, 1, size=(4, 8))
    jac = nw.jacobian_weights(w, x)
    eps = 1e-6
    fd = np.empty_like(jac)
    for p in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[p] += eps
        tm[p] -= eps
        fd[:, :, p] = (
            nw.forward(nw.unpack(tp, 7, 8), x)[0] - nw.forward(nw.unpack(tm, 7, 8), x)[0]
        ) / (2 * eps)
    np.testing.assert_allclose(jac, fd, atol=1e-8)


def test_input_jacobian_matches_finite_differences(rng):
    _, w = _weights(rng)
    x = rng.uniform(-1, 1, size=(3, 8))
    jac = nw.jacobian_inputs(w, x)
    eps = 1e-6
    for i in range(8):
        xp, xm = x.copy(), x.copy()
        xp[:, i] += eps
        xm[:, i] -= eps
        fd = (nw.forward(w, xp)[0] - nw.forward(w, xm)[0]) / (2 * eps)
        np.testing.assert_allclose(jac[:, :, i], fd, atol=1e-8)


def test_structured_normal_equations_equal_those_of_the_full_jacobian(rng):
    _, w = _weights(rng)
    x = rng.uniform(-1, 1, size=(50, 8))
    t = rng.normal(size=(50, 2))
    r, jtj, jtr = nw.normal_equations(w, x, t)
    jac = nw.jacobian_weights(w, x).reshape(100, -1)
    np.testing.assert_allclose(r, (nw.forward(w, x)[0] - t).ravel(), rtol=1e-14)
    np.testing.assert_allclose(jtj, jac.T @ jac, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(jtr, jac.T @ r, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n_y, n_u", [(2, 2), (3, 1)])
def test_horizon_rollout_jacobian_matches_finite_differences(rng, n_y, n_u):
    hidden, n_in = 4, 2 * n_y + 2 * n_u
    theta = rng.normal(scale=0.5, size=hidden * (n_in + 1) + 2 * (hidden + 1))
    us = rng.uniform(-1, 1, size=(30, 2))
    ys = rng.uniform(-1, 1, size=(30, 2))
    starts = np.array([3, 10, 20])
    w = nw.unpack(theta, hidden, n_in)
    yh, jac = nw.horizon_rollout(w, us, ys, starts, 5, n_y, n_u, with_jacobian=True)
    assert yh.shape == (3, 5, 2) and jac.shape == (3, 5, 2, theta.size)
    eps = 1e-6
    for p in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[p] += eps
        tm[p] -= eps
        fp, _ = nw.horizon_rollout(nw.unpack(tp, hidden, n_in), us, ys, starts, 5, n_y, n_u)
        fm, _ = nw.horizon_rollout(nw.unpack(tm, hidden, n_in), us, ys, starts, 5, n_y, n_u)
        np.testing.assert_allclose(jac[..., p], (fp - fm) / (2 * eps), atol=1e-7)


def test_horizon_rollout_first_step_is_the_one_step_prediction(rng):
    theta, w = _weights(rng)
    us = rng.uniform(-1, 1, size=(20, 2))
    ys = rng.uniform(-1, 1, size=(20, 2))
    starts = np.arange(2, 15)
    yh, _ = nw.horizon_rollout(w, us, ys, starts, 3, 2, 2)
    one, _ = nw.forward(w, lagged_features(us, ys, 2, 2))
    np.testing.assert_allclose(yh[:, 0], one[starts - 2], rtol=1e-13)


def test_float32_gram_is_close_to_float64(rng):
    _, w = _weights(rng)
    x = rng.uniform(-1, 1, size=(5000, 8))
    t = rng.normal(size=(5000, 2))
    r64, a64, b64 = nw.normal_equations(w, x, t)
    r32, a32, b32 = nw.normal_equations(w, x, t, gram_dtype=np.float32)
    np.testing.assert_array_equal(r32, r64)
    np.testing.assert_array_equal(b32, b64)
    assert a32.dtype == np.float64
    np.testing.assert_allclose(a32, a64, rtol=0, atol=1e-5 * np.abs(a64).max())
