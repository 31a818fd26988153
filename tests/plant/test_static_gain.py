"""The twin's small-signal static gain: equilibria against the dynamics, and refused inputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.errors import InputError
from flexmpc.plant import (
    DEFAULT_OPERATING_POINT_V,
    FlexurePrinterTwin,
    PlantParams,
    small_signal_gain_N_per_V,
)
from flexmpc.plant.spec import resolve_plant
from tests.conftest import examples


def _settled_force_N(params: PlantParams, u0_V, u1_V, hold_s: float = 3.0) -> np.ndarray:
    """The disturbance-free twin started at rest under ``u0_V``, then ``u1_V`` held: the change
    of the true contact force at the end of the hold (20 viscoelastic time constants), N."""
    twin = FlexurePrinterTwin(dataclasses.replace(params, disturbances=False), seed=0)
    twin.reset(seed=0, u0_V=np.asarray(u0_V, dtype=float))
    before = twin.true_contact_force_N
    for _ in range(int(round(hold_s / params.control_period_s))):
        twin.step(np.asarray(u1_V, dtype=float))
    return twin.true_contact_force_N - before


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
def test_gain_predicts_the_settled_response_of_a_small_step(variant):
    # the equilibria's gain against the twin's own dynamics: a 0.05 V step on each end, held
    # until the stamp's over-stress has relaxed, moves both forces by G du within 1 %
    params = resolve_plant(variant)
    gain = small_signal_gain_N_per_V(params)
    u0 = np.asarray(DEFAULT_OPERATING_POINT_V)
    for j in range(2):
        du = np.zeros(2)
        du[j] = 0.05
        change = _settled_force_N(params, u0, u0 + du)
        np.testing.assert_allclose(change, gain @ du, rtol=0.01, atol=2e-3)


def test_gain_at_the_default_point_is_that_of_a_coupled_stiff_machine():
    gain = small_signal_gain_N_per_V()
    assert np.all(gain > 0.0)  # more command, more force at both ends (the roller couples them)
    assert np.all(np.diag(gain) > 2.5 * gain[[0, 1], [1, 0]])
    # the nonlinear contact stiffens with force: the gain grows with the command
    higher = small_signal_gain_N_per_V(u_V=(5.5, 1.5))
    assert np.all(np.diag(higher) > np.diag(gain))


@given(u_inner=st.floats(3.5, 6.0), u_outer=st.floats(0.5, 2.0), du=st.floats(0.01, 0.1))
@settings(max_examples=examples(10), deadline=None)
def test_gain_is_the_local_slope_of_the_equilibria(u_inner, u_outer, du):
    # a central difference: the forces at u +- d on either end differ by 2 G d to second order
    # in d, for any operating point and any step
    u0 = np.array([u_inner, u_outer])
    gain = small_signal_gain_N_per_V(u_V=u0, du_V=du)
    fine = small_signal_gain_N_per_V(u_V=u0, du_V=du / 4)
    np.testing.assert_allclose(gain, fine, rtol=2e-3 * (1 + (du / 0.05) ** 2))


@pytest.mark.parametrize("kwargs, name", [
    ({"u_V": (4.75,)}, "u_V"),
    ({"u_V": (np.nan, 1.0)}, "u_V"),
    ({"u_V": (4.75, 1e3)}, "u_V"),
    ({"u_V": "high"}, "u_V"),
    ({"du_V": 0.0}, "du_V"),
    ({"du_V": -0.1}, "du_V"),
    ({"du_V": 5.0}, "du_V"),
    ({"du_V": True}, "du_V"),
    ({"params": "fast"}, "params"),
])
def test_bad_arguments_are_refused_by_name(kwargs, name):
    with pytest.raises(InputError, match=name) as err:
        small_signal_gain_N_per_V(**kwargs)
    assert err.value.param == name
