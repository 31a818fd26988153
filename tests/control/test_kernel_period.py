"""The compiled period of the Gauss-Newton NN-MPC (``kernel_period.gn_period``) is its numpy
body (``NNMPC._step_python``), bit for bit: commands, predictions, estimates, statuses and
every diagnostic, over closed loops of every setting the fused path serves."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexmpc.control import NNMPC, NNMPCConfig
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import simulate_closed_loop
from flexmpc.sim.references import StepReference
from tests.conftest import examples

_REF = StepReference(levels_N=(12.0, 14.5, 10.5, 13.0), hold_s=0.3)


def _run(model, config: NNMPCConfig, fused: bool, seed: int):
    twin = FlexurePrinterTwin(seed=seed)
    ctrl = NNMPC(model, config, control_period_s=twin.control_period_s)
    assert ctrl._fused  # the Gauss-Newton solver takes the compiled path
    ctrl._fused = fused
    return simulate_closed_loop(twin, ctrl, _REF, 1.2, seed=seed), ctrl


def _same_info(a, b) -> bool:
    def same(x, y):
        return (x == y) or (isinstance(x, float) and np.isnan(x) and np.isnan(y))
    return (same(a.cost, b.cost) and a.iterations == b.iterations and a.status == b.status
            and np.array_equal(a.prediction_N, b.prediction_N)
            and np.array_equal(a.output_bias, b.output_bias) and a.extra == b.extra)


@settings(max_examples=examples(12), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    disturbance=st.sampled_from(["input", "output"]),
    bias_gain=st.sampled_from([0.0, 0.3, 1.0]),
    late_weight=st.sampled_from([0.0, 0.5]),
    move_weight=st.sampled_from([0.1, 0.3]),
    warm_start=st.booleans(),
    delay_steps=st.sampled_from([0, 1]),
    online_rate=st.sampled_from([0.0, 1e-3]),
    seed=st.integers(0, 3),
)
def test_the_compiled_period_is_the_numpy_body(model, disturbance, bias_gain, late_weight,
                                               move_weight, warm_start, delay_steps,
                                               online_rate, seed):
    config = NNMPCConfig(solver="gn", disturbance_model=disturbance, bias_gain=bias_gain,
                         late_weight=late_weight, move_weight=move_weight,
                         warm_start=warm_start, delay_steps=delay_steps,
                         online_rate=online_rate)
    (fused, cf), (plain, cp) = _run(model, config, True, seed), _run(model, config, False, seed)
    np.testing.assert_array_equal(fused.u_V, plain.u_V)
    np.testing.assert_array_equal(fused.y_N, plain.y_N)
    assert all(_same_info(a, b) for a, b in zip(fused.info, plain.info, strict=True))
    np.testing.assert_array_equal(cf.plan_V, cp.plan_V)
    np.testing.assert_array_equal(cf.estimator.b2, cp.estimator.b2)
    np.testing.assert_array_equal(cf.estimator.w1, cp.estimator.w1)


@settings(max_examples=examples(8), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    disturbance=st.sampled_from(["input", "output"]),
    late_weight=st.sampled_from([0.0, 0.5]),
    weights=st.sampled_from([(0.3, 0.0), (0.0, 30.0), (1.0, 100.0)]),
    sensor_filter_s=st.sampled_from([0.0, 0.02, 0.05]),
    delay_steps=st.sampled_from([0, 1]),
    seed=st.integers(0, 3),
)
def test_the_compiled_period_is_the_numpy_body_with_the_true_force(
        model, disturbance, late_weight, weights, sensor_filter_s, delay_steps, seed):
    config = NNMPCConfig(solver="gn", disturbance_model=disturbance, bias_gain=0.3,
                         late_weight=late_weight, delay_steps=delay_steps,
                         sensor_filter_s=sensor_filter_s, true_force_weight=weights[0],
                         overshoot_weight=weights[1])
    (fused, cf), (plain, cp) = _run(model, config, True, seed), _run(model, config, False, seed)
    assert cf.problem.true_force_on
    np.testing.assert_array_equal(fused.u_V, plain.u_V)
    assert all(_same_info(a, b) for a, b in zip(fused.info, plain.info, strict=True))
    np.testing.assert_array_equal(cf.plan_V, cp.plan_V)
    np.testing.assert_array_equal(cf.estimator.b2, cp.estimator.b2)


def test_the_compiled_period_reports_saturation_like_the_numpy_body(model):
    # a set point beyond reach: the command sits at its limit
    config = NNMPCConfig(solver="gn", bias_gain=0.3, disturbance_model="input")
    ref = StepReference(levels_N=(12.0, 60.0), hold_s=0.4)
    runs = []
    for fused in (True, False):
        twin = FlexurePrinterTwin(seed=0)
        ctrl = NNMPC(model, config, control_period_s=twin.control_period_s)
        ctrl._fused = fused
        runs.append(simulate_closed_loop(twin, ctrl, ref, 0.8, seed=0))
    statuses = [i.status for i in runs[0].info]
    assert "saturated" in statuses
    assert statuses == [i.status for i in runs[1].info]
    np.testing.assert_array_equal(runs[0].u_V, runs[1].u_V)


@pytest.mark.parametrize("fused", [True, False])
def test_a_bad_input_is_refused_and_changes_nothing(model, fused):
    ctrl = NNMPC(model, NNMPCConfig(solver="gn", bias_gain=0.3))
    ctrl._fused = fused
    p = ctrl.preview_steps
    ctrl.step(np.array([12.0, 12.0]), np.full((p, 2), 12.0))
    before = (ctrl.plan_V.copy(), ctrl.estimator.b2.copy(), ctrl.last_info)
    bad_ref = np.full((p, 2), 12.0)
    bad_ref[p - 1, 1] = np.nan
    with pytest.raises(InputError, match="reference_future"):
        ctrl.step(np.array([12.0, 12.0]), bad_ref)
    with pytest.raises(InputError, match="y_measured"):
        ctrl.step(np.array([np.inf, 12.0]), np.full((p, 2), 12.0))
    np.testing.assert_array_equal(ctrl.plan_V, before[0])
    np.testing.assert_array_equal(ctrl.estimator.b2, before[1])
    assert ctrl.last_info is before[2]
