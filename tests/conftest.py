"""Shared fixtures, and the hypothesis profiles (docs/testing.md)."""

from __future__ import annotations

import os
import time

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


def wait_until(pred, what: str, timeout_s: float = 30.0, every_s: float = 0.01):
    """Poll ``pred()`` until it returns a true value, and return that value; fail naming
    ``what`` after ``timeout_s`` of wall time. For conditions another thread or process brings
    about (a server's tick, a flushed file): a generous deadline instead of a fixed sleep."""
    t_end = time.monotonic() + timeout_s
    while True:
        value = pred()
        if value:
            return value
        assert time.monotonic() < t_end, f"not within {timeout_s} s: {what}"
        time.sleep(every_s)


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


# ------------------------------------------------------ identified models: one per size
# Every test that needs an identified model of the default twin takes one of these; each is
# identified once per session (docs/testing.md). Tests of identification itself (the
# `identify` command, fitting, lag selection, `flexmpc reproduce`'s preparation) identify
# their own.
@pytest.fixture(scope="session")
def small_ident():
    """The small identification: the paper's NARX network on 4000 samples (40 s) of the pulse
    train in the paper's box, seed 0, 80/20 split, 40 LM iterations from one start
    (:class:`~flexmpc.ident.IdentResult`: the model, its train and test records, metrics)."""
    from flexmpc.ident import PAPER_RANGES_V, NarxConfig, identify_on_plant

    return identify_on_plant(FlexurePrinterTwin(seed=0), n_samples=4000, seed=0,
                             config=NarxConfig(max_iter=40, restarts=1, seed=0),
                             ranges_V=PAPER_RANGES_V)


@pytest.fixture(scope="session")
def small_model_file(small_ident, tmp_path_factory):
    """The small model as a ``.npz`` file (``m.npz``), for the command-line tests."""
    path = tmp_path_factory.mktemp("small_model") / "m.npz"
    small_ident.model.save(path)
    return path


@pytest.fixture(scope="session")
def paper_model():
    """The paper-size model: the paper's NARX network on 8000 samples (80 s) of the pulse
    train in the paper's box, seed 0, 80/20 split, the default LM iterations from one start."""
    from flexmpc.ident import PAPER_RANGES_V, NarxConfig, identify_on_plant

    res = identify_on_plant(FlexurePrinterTwin(seed=0), n_samples=8000, seed=0,
                            config=NarxConfig(restarts=1, seed=0), ranges_V=PAPER_RANGES_V)
    return res.model


@pytest.fixture(scope="session")
def model(paper_model):
    """The controller and C-export tests' model: the paper-size one."""
    return paper_model
