"""check_plant passes on the twin and catches broken plants."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.checks import check_plant
from flexmpc.plant import FlexurePrinterTwin


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_twin_conforms(backend):
    check_plant(FlexurePrinterTwin(backend=backend), n_steps=20)


class _AcceptsNaN(FlexurePrinterTwin):
    def step(self, u):
        u = np.asarray(u, dtype=float)
        if u.shape == (2,) and not np.all(np.isfinite(u)):
            return np.zeros(2)
        return super().step(u)


class _NoisyWithoutSeed(FlexurePrinterTwin):
    def reset(self, *, seed=None, u0_V=None):
        return super().reset(seed=None, u0_V=u0_V)


def test_plant_accepting_nan_fails():
    with pytest.raises(AssertionError, match="must raise ValueError"):
        check_plant(_AcceptsNaN(), n_steps=10)


def test_plant_ignoring_seed_fails():
    with pytest.raises(AssertionError, match="identical"):
        check_plant(_NoisyWithoutSeed(), n_steps=10)
