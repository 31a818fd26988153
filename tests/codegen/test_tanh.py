"""The inlined ``tanh`` of the kernels (and of the exported C step) against numpy's."""

from __future__ import annotations

import numba as nb
import numpy as np

from flexmpc.control import kernels as K


@nb.njit
def _tanh_all(z, out):
    for i in range(z.size):
        out[i] = K._tanh(z[i])


def test_tanh_within_two_ulp_of_numpy_and_odd():
    rng = np.random.default_rng(3)
    z = np.concatenate([rng.normal(0.0, 3.0, 200_000), rng.uniform(-1e-3, 1e-3, 10_000),
                        np.linspace(0.6, 0.65, 1001), np.linspace(21.5, 22.5, 101),
                        [0.0, 1e-300, 5e-324, 30.0, 1e3]])
    z = np.concatenate([z, -z])
    got = np.empty_like(z)
    _tanh_all(z, got)
    want = np.tanh(z)
    rel = np.abs(got - want) / np.maximum(np.abs(want), np.finfo(float).tiny)
    assert rel.max() <= 2 * np.finfo(float).eps, rel.max()
    half = z.size // 2
    np.testing.assert_array_equal(got[half:], -got[:half])
    assert np.all(np.abs(got) <= 1.0)
