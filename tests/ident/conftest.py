"""Shared fixtures of the identification tests: one small twin record and its fitted model."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.ident import NarxConfig, excitation_data
from flexmpc.plant import FlexurePrinterTwin


@pytest.fixture(scope="session")
def twin_record():
    """4000 samples (40 s) of the paper's pulse train on the default twin, seed 0."""
    return excitation_data(FlexurePrinterTwin(seed=0), n_samples=4000, seed=0)


@pytest.fixture(scope="session")
def small_net(small_ident, twin_record):
    """A paper-sized NARX network fitted quickly on the first 3200 samples of ``twin_record``:
    tests/conftest.py's small model, identified on that same record."""
    net = small_ident.model
    assert np.array_equal(small_ident.train.u, twin_record.u[:3200])
    assert net.config == NarxConfig(max_iter=40, restarts=1, seed=0)
    return net


@pytest.fixture()
def rng():
    return np.random.default_rng(12345)
