"""The one NARX rollout: compiled kernel, numpy reference and the free run of NarxNet agree."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.narx import NarxWeights, free_run, rollout, rollout_ref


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


def test_kernel_rollout_equals_reference(rng):
    w = NarxWeights.random(rng)
    y_hist = rng.uniform(-1, 1, (2, 2))
    u_hist = rng.uniform(-1, 1, (2, 2))
    u_fix = rng.uniform(-1, 1, (1, 2))
    U = rng.uniform(-1, 1, (3, 2))
    h = 9
    x, hid, yp = np.zeros((h, 8)), np.zeros((h, 7)), np.zeros((h, 2))
    for n_fix in (0, 1):
        rollout(w.w1, w.b1, w.w2, w.b2, y_hist, u_hist, u_fix, n_fix, U, x, hid, yp)
        ref, feats, hids = rollout_ref(w.w1, w.b1, w.w2, w.b2, y_hist, u_hist, u_fix, n_fix,
                                       U, h)
        np.testing.assert_allclose(yp, ref, rtol=0, atol=1e-13)
        np.testing.assert_allclose(x, feats, rtol=0, atol=1e-13)
