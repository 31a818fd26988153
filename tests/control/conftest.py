"""Shared fixtures of the controller tests (their model, ``model``, is tests/conftest.py's
paper-size one)."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture()
def rng():
    return np.random.default_rng(2024)
