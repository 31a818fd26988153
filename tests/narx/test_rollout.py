"""The one NARX rollout: compiled kernel, numpy reference and the free run of NarxNet agree."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.narx import NarxWeights, free_run, rollout, rollout_ref
from flexmpc.narx.rollout import network_ref
from tests.conftest import examples


def _loop(w: NarxWeights, y0_s: np.ndarray, u_s: np.ndarray) -> np.ndarray:
    """Eq. (2) fed back sample by sample, written directly from the feature definition."""
    lag = y0_s.shape[0]
    ys = list(y0_s)
    for k in range(lag, u_s.shape[0]):
        x = np.concatenate([ys[k - i] for i in range(1, w.n_y + 1)]
                           + [u_s[k - i] for i in range(1, w.n_u + 1)])
        ys.append(w.predict_scaled(x))
    return np.array(ys[lag:])


@pytest.mark.parametrize(("n_y", "n_u"), [(2, 2), (1, 3), (3, 1)])
def test_free_run_is_the_recursion_of_eq_2(n_y, n_u):
    rng = np.random.default_rng(n_y * 10 + n_u)
    w = NarxWeights.random(rng, n_y=n_y, n_u=n_u)
    lag = max(n_y, n_u)
    u_s = rng.uniform(-1.2, 1.2, (300, 2))
    y0_s = rng.uniform(-1.0, 1.0, (lag, 2))
    got = free_run(w.w1, w.b1, w.w2, w.b2, y0_s, u_s, n_u)
    np.testing.assert_allclose(got, _loop(w, y0_s, u_s), rtol=0, atol=1e-12)


def _kernel(w, y_hist, u_hist, u_fix, n_fix, edge, U, h):
    x, hid, dlt, yp = (np.zeros((h, 2 * (w.n_y + w.n_u))), np.zeros((h, w.hidden)),
                       np.zeros((h, w.hidden)), np.zeros((h, 2)))
    rollout(w.w1, w.b1, w.w2, w.b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, yp)
    return yp, x


@settings(max_examples=examples(60), deadline=None)
@given(seed=st.integers(0, 10_000), edge=st.sampled_from([np.inf, 1.0, 1.25, 0.3]),
       spread=st.floats(0.5, 4.0), n_fix=st.integers(0, 1))
def test_kernel_rollout_equals_reference_inside_and_beyond_the_box(seed, edge, spread, n_fix):
    rng = np.random.default_rng(seed)
    w = NarxWeights.random(rng)
    y_hist = rng.uniform(-spread, spread, (2, 2))
    u_hist = rng.uniform(-spread, spread, (2, 2))
    u_fix = rng.uniform(-spread, spread, (1, 2))
    U = rng.uniform(-spread, spread, (3, 2))
    yp, x = _kernel(w, y_hist, u_hist, u_fix, n_fix, edge, U, 9)
    ref, feats, _ = rollout_ref(w.w1, w.b1, w.w2, w.b2, y_hist, u_hist, u_fix, n_fix, U, 9,
                                edge)
    scale = max(1.0, float(np.max(np.abs(ref))))
    np.testing.assert_allclose(yp, ref, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(x, feats, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("edge", [1.0, 1.25])
def test_extension_is_continuous_with_continuous_gradient_at_the_boundary(rng, edge):
    """Value and slope of the network along each feature, just inside and just beyond the
    edge, agree (first-order extension), and the slope beyond is the slope at the edge."""
    w = NarxWeights.random(rng)
    base = rng.uniform(-0.5, 0.5, 8)
    h = 1e-6
    for i in range(8):
        for sign in (1.0, -1.0):
            def f(v, i=i):
                x = base.copy()
                x[i] = v
                return network_ref(w.w1, w.b1, w.w2, w.b2, x, edge)[0]

            b = sign * edge
            jump = f(b + sign * 1e-9) - f(b - sign * 1e-9)
            np.testing.assert_allclose(jump, 0.0, atol=1e-8)
            slope_in = (f(b - sign * h) - f(b - sign * 3 * h)) / (2 * h) * sign
            slope_out = (f(b + sign * 3 * h) - f(b + sign * h)) / (2 * h) * sign
            np.testing.assert_allclose(slope_out, slope_in, atol=1e-5)
            far = (f(b + sign * 2.0) - f(b + sign * 1.0)) * sign  # linear beyond: same slope
            np.testing.assert_allclose(far, slope_out, atol=1e-5)
            plain = (f(b - sign * h) - f(b - sign * 3 * h)) / (2 * h) * sign
            assert np.all(np.sign(far) == np.sign(plain)) or np.allclose(far, 0.0, atol=1e-5)
