"""Fixtures of the benchmark tests: a small identified model of the default twin."""

from __future__ import annotations

import pytest

from flexmpc.ident import PAPER_RANGES_V, NarxConfig, identify_on_plant
from flexmpc.plant import FlexurePrinterTwin


@pytest.fixture(scope="session")
def model():
    """A NARX network fitted on 4000 samples (40 s) of the pulse train, seed 0."""
    res = identify_on_plant(FlexurePrinterTwin(seed=0), n_samples=4000, seed=0,
                            config=NarxConfig(restarts=1, seed=0, max_iter=60), ranges_V=PAPER_RANGES_V)
    return res.model
