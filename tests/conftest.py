"""Shared fixtures."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.plant import FlexurePrinterTwin, PlantParams


@pytest.fixture(scope="session")
def quiet_params() -> PlantParams:
    """The twin without disturbances or quantisation: clean physics."""
    return PlantParams(disturbances=False, loadcell_resolution_N=0.0)


def settle(params: PlantParams, u_V, n: int = 150) -> np.ndarray:
    """True contact force (N, shape (2,)) after holding ``u_V`` from its equilibrium."""
    twin = FlexurePrinterTwin(params)
    twin.reset(u0_V=u_V)
    for _ in range(n):
        twin.step(np.asarray(u_V, dtype=float))
    return twin.true_contact_force_N
