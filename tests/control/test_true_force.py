"""The true contact force behind the load cell in the NN-MPC: settings, where the sensor's
filter comes from, what the controller says when it is unknown, offset-free adaptation and the
overshoot bound on a step."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexmpc.control import NNMPCConfig
from flexmpc.control.nnmpc import sensor_filter_of
from flexmpc.control.registry import make_controller
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.sim import ConstantReference, StepReference, simulate_closed_loop
from flexmpc.sim.metrics import rmse_N, steady_state_error_N, step_overshoot_pct

MISMATCHED = dataclasses.replace(PlantParams(), flexure_stiffness_N_per_mm=12.0,
                                 stamp_modulus_MPa=1.2)
#: The load cell's filter of the calibrated twin, s.
FILTER_S = 0.02
ON = {"sensor_filter_s": FILTER_S, "true_force_weight": 0.3, "overshoot_weight": 30.0}


@pytest.mark.parametrize("field, value", [
    ("sensor_filter_s", -0.01), ("sensor_filter_s", 5.0), ("sensor_filter_s", "soon"),
    ("true_force_weight", -1.0), ("overshoot_weight", math.nan), ("overshoot_share", 1.5),
    ("overshoot_band_N", -0.1), ("overshoot_floor_N", math.inf)])
def test_bad_true_force_settings_are_refused_naming_the_field(field, value):
    with pytest.raises(InputError, match=field):
        NNMPCConfig(solver="gn", **{field: value})


@pytest.mark.parametrize("field", ["true_force_weight", "overshoot_weight"])
def test_the_true_force_terms_need_gauss_newton(field):
    with pytest.raises(InputError, match=f"{field}.*'gn'"):
        NNMPCConfig(solver="gd", **{field: 1.0})


class _Filed:
    """A model as loaded from a file: the network and its metadata."""

    def __init__(self, model, meta):
        self._model, self.metadata_ = model, meta

    def __getattr__(self, name):
        return getattr(self._model, name)


@pytest.mark.parametrize("meta, expected", [
    ({"sensor_filter_s": 0.02, "sensor_filter_source": "twin"}, (0.02, "twin")),
    ({"sensor_filter_s": 0.03, "sensor_filter_source": "option"}, (0.03, "option")),
    ({"sensor_filter_s": None, "sensor_filter_source": "unknown"}, (None, "unknown")),
    ({}, (None, "unknown"))])
def test_the_sensor_filter_comes_from_the_model_file_when_its_source_is_stated(model, meta,
                                                                               expected):
    filed = _Filed(model, meta)
    assert sensor_filter_of(filed, NNMPCConfig()) == expected
    # a number in the settings wins; "unknown" switches the file's value off
    assert sensor_filter_of(filed, NNMPCConfig(sensor_filter_s=0.01)) == (0.01, "config")
    assert sensor_filter_of(filed, NNMPCConfig(sensor_filter_s="unknown")) == (None, "unknown")


def _loop(model, config, reference, duration_s, params=None, seed=0):
    twin = FlexurePrinterTwin(params or PlantParams(), seed=seed)
    ctrl = make_controller("adaptive", model=model, config=config,
                           input_limits_V=twin.input_limits_V)
    return simulate_closed_loop(twin, ctrl, reference, duration_s, seed=seed), ctrl


def test_an_unknown_sensor_filter_turns_the_terms_off_and_says_so(model):
    """Unknown filter: the commands are those of the terms off, bit for bit, and every
    period's info says the true-force terms are off."""
    ref = StepReference(levels_N=(12.0, 14.0, 11.0), hold_s=0.5)
    unknown = dict(ON, sensor_filter_s="unknown")
    res, ctrl = _loop(model, unknown, ref, 1.5)
    off, _ = _loop(model, None, ref, 1.5)
    assert not ctrl.problem.true_force_on
    np.testing.assert_array_equal(res.u_V, off.u_V)
    assert all(i.extra.get("true_force") == "off: the sensor filter is unknown"
               for i in res.info)
    assert all("true_force" not in i.extra for i in off.info)


@pytest.mark.parametrize("level_N", [10.0, 12.0, 14.0])
def test_offset_free_adaptation_holds_with_the_true_force_terms_on_a_mismatched_twin(model,
                                                                                    level_N):
    """The disturbance estimate still removes the steady-state error: at rest the true force
    and the reading are one, so the terms agree with the measured rows there."""
    res, ctrl = _loop(model, ON, ConstantReference(level_N=level_N), 6.0, params=MISMATCHED)
    off, _ = _loop(model, None, ConstantReference(level_N=level_N), 6.0, params=MISMATCHED)
    assert ctrl.problem.true_force_on
    assert np.all(np.abs(steady_state_error_N(res)) < 0.03)
    assert np.all(rmse_N(res, skip_s=1.0) < 0.075)
    # the status says what the terms-off loop's says (at 10 N the mismatch takes the network
    # beyond its box: "extrapolating"), and never saturated or non-finite
    assert set(res.status[-100:]) <= set(off.status) | {"ok"}
    assert not {"saturated", "nonfinite"} & set(res.status)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_overshoot_bound_lowers_the_true_force_overshoot_on_steps(model, seed):
    """On a twin whose load cell filters at 20 ms, the bound on the true force's overshoot
    lowers that overshoot on steps (the terms off as the baseline, same seed)."""
    params = dataclasses.replace(PlantParams(), loadcell_filter_time_constant_s=FILTER_S)
    ref = StepReference(levels_N=(12.0, 14.0, 11.0, 13.0, 12.0), hold_s=1.0)
    on, _ = _loop(model, dict(ON, true_force_weight=0.0, overshoot_weight=100.0), ref, 5.0,
                  params=params, seed=seed)
    off, _ = _loop(model, None, ref, 5.0, params=params, seed=seed)
    over_on = np.mean(step_overshoot_pct(on.time_s, on.true_force_N, on.reference_N))
    over_off = np.mean(step_overshoot_pct(off.time_s, off.true_force_N, off.reference_N))
    assert over_on < over_off
