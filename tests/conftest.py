"""Shared fixtures, and the hypothesis profiles (docs/testing.md)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

from flexmpc.plant import FlexurePrinterTwin, PlantParams

# ------------------------------------------------------------------------------ hypothesis
#: "ci" (the default, as `make test` runs): the same examples on every run (derandomised, no
#: example database), each test's own example count, no per-example deadline (a loaded 2-core
#: machine stalls); "thorough" (HYPOTHESIS_PROFILE=thorough): random examples, ten times as
#: many, the example database on.
HYPOTHESIS_PROFILE = os.environ.get("HYPOTHESIS_PROFILE") or "ci"
settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("thorough", derandomize=False, deadline=None, max_examples=1000,
                          print_blob=True)
settings.load_profile(HYPOTHESIS_PROFILE)

#: how many times its CI example count a property test runs in the current profile
EXAMPLES_FACTOR = 10 if HYPOTHESIS_PROFILE == "thorough" else 1


def examples(n: int) -> int:
    """A property test's example count: ``n`` in CI, ten times ``n`` in "thorough"."""
    return n * EXAMPLES_FACTOR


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
