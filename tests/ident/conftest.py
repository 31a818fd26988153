"""Shared fixtures of the identification tests: one small twin record, one small fitted model."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.ident import NarxConfig, NarxNet, excitation_data
from flexmpc.plant import FlexurePrinterTwin


@pytest.fixture(scope="session")
def twin_record():
    """4000 samples (40 s) of the paper's pulse train on the default twin, seed 0."""
    return excitation_data(FlexurePrinterTwin(seed=0), n_samples=4000, seed=0)


@pytest.fixture(scope="session")
def small_net(twin_record):
    """A paper-sized NARX network fitted quickly on the first 3200 samples."""
    cfg = NarxConfig(max_iter=40, restarts=1, seed=0)
    return NarxNet(cfg).fit(twin_record.u[:3200], twin_record.y[:3200])


@pytest.fixture()
def rng():
    return np.random.default_rng(12345)
