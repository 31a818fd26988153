"""The signal-chain parts of the calibrated twin (I/O delay, load-cell filter), the named plant
variants, and that the fast twin is unchanged by them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.ident.excitation import pulse_train
from flexmpc.plant import FlexurePrinterTwin, PlantParams, PlantParamsError
from flexmpc.plant.params import PLANT_VARIANTS, plant_variant
from tests.conftest import examples, settle


def readings(params: PlantParams, u: np.ndarray, backend: str = "numba") -> np.ndarray:
    twin = FlexurePrinterTwin(params, seed=3, backend=backend)
    twin.reset(seed=3)
    return np.array([twin.step(x) for x in u])


def test_fast_variant_is_the_default_twin_without_chain():
    assert plant_variant("fast") == PlantParams()
    p = PlantParams()
    assert p.command_delay_periods == 0 and p.loadcell_filter_time_constant_s == 0.0


@given(st.integers(min_value=1, max_value=4))
@settings(max_examples=examples(4), deadline=None)
def test_command_delay_shifts_the_response_by_whole_periods(delay):
    quiet = PlantParams(disturbances=False, loadcell_resolution_N=0.0)
    u = pulse_train(60, seed=1)
    y0 = readings(quiet, u)
    yd = readings(dataclasses.replace(quiet, command_delay_periods=delay), u)
    np.testing.assert_allclose(yd[delay:], y0[:-delay], atol=1e-9)
    # before the first command arrives the plant holds its initial command's equilibrium
    held = readings(quiet, np.tile(quiet.initial_command_V, (delay, 1)))
    np.testing.assert_allclose(yd[:delay], held, atol=1e-9)


@given(st.floats(min_value=0.002, max_value=0.2))
@settings(max_examples=examples(5), deadline=None)
def test_loadcell_filter_is_a_first_order_lowpass_of_the_reading(tau_s):
    quiet = PlantParams(disturbances=False, loadcell_resolution_N=0.0)
    u = pulse_train(60, seed=2)
    raw = readings(quiet, u)
    filt = readings(dataclasses.replace(quiet, loadcell_filter_time_constant_s=tau_s), u)
    a = np.exp(-quiet.control_period_s / tau_s)
    twin = FlexurePrinterTwin(quiet)
    x = twin.reset(seed=3)
    expected = []
    for r in raw:
        x = a * x + (1.0 - a) * r
        expected.append(x)
    np.testing.assert_allclose(filt, np.array(expected), atol=1e-9)


def test_calibrated_chain_keeps_the_static_map(quiet_params):
    cal = dataclasses.replace(plant_variant("calibrated"), disturbances=False,
                              loadcell_resolution_N=0.0)
    for corner in [(4.0, 0.5), (5.5, 1.5), (4.75, 1.0)]:
        np.testing.assert_allclose(settle(cal, corner, 300), settle(quiet_params, corner, 300),
                                   atol=1e-6)


def test_numba_equals_numpy_on_the_calibrated_twin():
    u = pulse_train(120, seed=4)
    cal = plant_variant("calibrated")
    np.testing.assert_allclose(readings(cal, u, "numba"), readings(cal, u, "numpy"), atol=1e-9)


def test_calibrated_variant_slows_the_measured_step():
    quiet = PlantParams(disturbances=False, loadcell_resolution_N=0.0)
    cal = dataclasses.replace(plant_variant("calibrated"), disturbances=False,
                              loadcell_resolution_N=0.0)
    u = np.tile([5.0, 1.3], (40, 1))

    def t90(params):
        twin = FlexurePrinterTwin(params)
        y0 = twin.reset(u0_V=(4.5, 1.0))
        y = np.array([twin.step(x) for x in u])
        frac = (y[:, 0] - y0[0]) / (y[-1, 0] - y0[0])
        return int(np.argmax(frac >= 0.9))

    assert t90(cal) > t90(quiet) + cal.command_delay_periods


def test_variant_toml_and_bad_names(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text('variant = "calibrated"\n[plant]\nflexure_stiffness_N_per_mm = 12.0\n')
    p = PlantParams.from_toml(f)
    cal = plant_variant("calibrated")
    assert p == dataclasses.replace(cal, flexure_stiffness_N_per_mm=12.0)
    f.write_text('variant = "slow"\n[plant]\n')
    with pytest.raises(PlantParamsError, match="variant 'slow'"):
        PlantParams.from_toml(f)
    with pytest.raises(PlantParamsError, match="command_delay_periods"):
        PlantParams(command_delay_periods=-1)
    with pytest.raises(PlantParamsError, match="loadcell_filter_time_constant_s"):
        PlantParams(loadcell_filter_time_constant_s=2.0)
    assert set(PLANT_VARIANTS) == {"fast", "calibrated"}
