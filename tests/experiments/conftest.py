"""Fixtures of the reproduction tests: a tiny configuration and a model identified on it."""

from __future__ import annotations

import pytest

from flexmpc.experiments.base import Context, prepare
from flexmpc.experiments.config import ReproduceConfig, quick_config


def tiny_config(**overrides) -> ReproduceConfig:
    """A configuration whose every experiment runs in a second or two."""
    base = dict(
        name="tiny", ident_samples=3000, ident_restarts=1, ident_max_iter=40,
        table1_models=("arx",), grid_M=(1, 2), grid_P=(2, 7),
        step_levels_N=(12.0, 13.0), step_hold_s=1.0, ramp_hold_s=0.3, ramp_ramp_s=0.7,
        sine_duration_s=2.0, table3_hold_s=0.8, fig8_duration_s=2.5, fig12_duration_s=3.0,
        table5_duration_s=2.5, timing_steps=20, timing_M=(2,), timing_P=(2, 7), mc_draws=2,
        mc_duration_s=2.0, mc_controllers=("pid", "adaptive"), speed_sweep_mm_per_s=(1.0, 30.0),
        speed_duration_s=2.0, table4_controllers=("pid", "nnmpc", "adaptive"), table4_seeds=2,
        ident_lags=(2,),
    )
    base.update(overrides)
    return quick_config(**base)


@pytest.fixture(scope="session")
def tiny() -> ReproduceConfig:
    return tiny_config()


@pytest.fixture(scope="session")
def context(tiny: ReproduceConfig) -> Context:
    return prepare(tiny)
