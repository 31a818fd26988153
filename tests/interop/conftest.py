"""Fixtures of the ecosystem tests: one small identification of the default twin."""

from __future__ import annotations

import pytest

from flexmpc.ident import NarxConfig, identify_on_plant
from flexmpc.plant import FlexurePrinterTwin


@pytest.fixture(scope="session")
def ident():
    """The paper's NARX network on 4000 samples (40 s) of the pulse train, seed 0, 80/20 split."""
    return identify_on_plant(FlexurePrinterTwin(seed=0), n_samples=4000, seed=0,
                             config=NarxConfig(max_iter=40, restarts=1, seed=0))


@pytest.fixture(scope="session")
def model_path(ident, tmp_path_factory):
    """That model as a ``.npz`` file."""
    path = tmp_path_factory.mktemp("model") / "m.npz"
    ident.model.save(path)
    return path
