"""pid-2dof: set-point weighting, the preview feedforward through the measured inverse gain and
an optional chain inverse, bumpless start, anti-windup; closed loop on the fast and calibrated
twins; refused settings; the protocol's conformance."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.checks import check_controller
from flexmpc.control.nnmpc import NNMPCConfig
from flexmpc.control.pid import PIDConfig, PIDController
from flexmpc.control.registry import CONTROLLER_NAMES, default_config, make_controller
from flexmpc.errors import InputError
from flexmpc.plant import DEFAULT_OPERATING_POINT_V, FlexurePrinterTwin, small_signal_gain_N_per_V
from flexmpc.plant.spec import resolve_plant
from flexmpc.sim import simulate_closed_loop
from flexmpc.sim.metrics import rmse_N, step_response_metrics
from flexmpc.sim.references import RampReference, SineReference, StepReference
from flexmpc.tuning.pid_tuner import MAX_TRUE_OVERSHOOT_PCT, load_gains
from tests.conftest import examples

G = ((4.2, 1.36), (1.24, 4.36))


def _config(variant: str, name: str) -> PIDConfig:
    """The shipped gains of ``name`` for the twin ``variant`` (the registry's for ``fast``)."""
    if variant == "fast":
        return default_config(name)
    return PIDConfig.from_mapping(load_gains(variant)["controllers"][name]["gains"])


def _run(variant: str, name: str, reference, seed: int = 0):
    params = resolve_plant(variant)
    return simulate_closed_loop(FlexurePrinterTwin(params, seed=seed),
                                PIDController(_config(variant, name), name=name), reference,
                                seed=seed, settle_s=1.0)


# ------------------------------------------------------------------------------ the registry
def test_pid_2dof_is_a_named_controller_with_the_mpcs_preview():
    assert "pid-2dof" in CONTROLLER_NAMES
    ctrl = make_controller("pid-2dof", input_limits_V=[[0, 7], [-3, 4]], control_period_s=0.01)
    assert ctrl.name == "pid-2dof"
    assert ctrl.preview_steps == NNMPCConfig().prediction_horizon_steps
    cfg = ctrl.config
    assert cfg.static_gain_N_per_V is not None
    assert cfg.lead_rows <= cfg.preview_steps
    assert make_controller("pid-2dof", config={"setpoint_weight": [0.5, 0.5]}
                           ).config.setpoint_weight == (0.5, 0.5)


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
def test_feedforward_gain_is_the_measured_inverse_gain(variant):
    measured = small_signal_gain_N_per_V(resolve_plant(variant), u_V=DEFAULT_OPERATING_POINT_V)
    cfg = _config(variant, "pid-2dof")
    np.testing.assert_allclose(np.linalg.inv(cfg.static_gain_N_per_V), np.linalg.inv(measured),
                               rtol=1e-6)
    assert cfg.loop_delay_periods == resolve_plant(variant).loop_delay_periods
    # and the controller applies exactly that inverse: no feedback (the reading on the
    # reference), the command moves by G^-1 times the change of the fed-forward reference
    ctrl = PIDController(replace(cfg, kp_V_per_N=0.0, ki_V_per_N_s=0.0, kd_V_s_per_N=0.0))
    u0 = np.array([4.75, 1.0])
    ctrl.reset(np.full((4, 2), 12.0), np.tile(u0, (4, 1)))
    flat = np.full((cfg.preview_steps, 2), 12.0)
    ctrl.step(np.full(2, 12.0), flat)
    moved = flat.copy()
    moved[:, 0] += 1.0
    moved[:, 1] += 0.5
    x_before = ctrl.feedforward_reference_N(np.full(2, 12.0), flat)
    x_after = ctrl.feedforward_reference_N(np.full(2, 12.0), moved)
    u1 = ctrl.step(np.full(2, 12.0), moved)
    np.testing.assert_allclose(u1 - u0, np.linalg.solve(measured, x_after - x_before),
                               rtol=1e-5, atol=1e-9)


def test_pid_ff_gain_is_within_5_percent_of_the_measured_small_signal_gain():
    measured = small_signal_gain_N_per_V(u_V=DEFAULT_OPERATING_POINT_V)
    shipped = np.asarray(default_config("pid-ff").static_gain_N_per_V)
    assert np.max(np.abs(shipped - measured) / np.abs(measured)) <= 0.05


# ------------------------------------------------------------------------------- closed loop
#: Steps of 2, 3 and 4 N up and down (half of it down again); on 1 N steps the runout ripple
#: alone reads as about 35 % true-force overshoot for every controller (docs/control.md).
STEPS = [StepReference(levels_N=(12.0, 12.0 + d, 12.0, 12.0 - d / 2, 12.0), hold_s=2.0)
         for d in (2.0, 3.0, 4.0)]


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
@pytest.mark.parametrize("reference", [*STEPS, RampReference(), SineReference()],
                         ids=["step2", "step3", "step4", "ramp", "sine"])
def test_pid_2dof_tracks_as_well_as_pid(variant, reference):
    two = _run(variant, "pid-2dof", reference)
    pid = _run(variant, "pid", reference)
    assert np.all(np.isfinite(two.y_N))
    assert np.mean(rmse_N(two)) <= 1.1 * np.mean(rmse_N(pid))
    # the reading settles on every level: the last 0.5 s of the run is within the noise
    late = two.time_s >= two.time_s[-1] - 0.5
    assert np.all(np.abs(np.mean((two.reference_N - two.y_N)[late], axis=0)) < 0.05)


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
@pytest.mark.parametrize("reference", STEPS, ids=["step2", "step3", "step4"])
def test_pid_2dof_keeps_the_true_force_overshoot_within_the_bound(variant, reference):
    over = [step_response_metrics(_run(variant, "pid-2dof", reference, seed=s),
                                  true_force=True)[0] for s in (3, 4)]
    assert np.all(np.mean(over, axis=0) <= MAX_TRUE_OVERSHOOT_PCT)


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
def test_anti_windup_recovers_from_saturation(variant):
    # 3 s at an unreachable 60 N: the commands sit at their limits (and say so); 0.5 s after
    # the return to 12 N the reading (its 0.1 s means) is back within 0.1 N of it
    ref = StepReference(levels_N=(12.0, 60.0, 12.0), hold_s=3.0)
    params = resolve_plant(variant)
    ctrl = PIDController(replace(_config(variant, "pid-2dof")), name="pid-2dof")
    res = simulate_closed_loop(FlexurePrinterTwin(params, seed=0), ctrl, ref,
                               seed=0, settle_s=1.0)
    status = np.array([i.status for i in res.info])
    high = (res.time_s > 4.0) & (res.time_s < 5.5)  # the preview sees the return at 6 s
    assert np.all(status[high] == "saturated")
    after = res.y_N[(res.time_s >= 6.5)]
    means = after[: after.shape[0] // 10 * 10].reshape(-1, 10, 2).mean(axis=1)
    assert np.all(np.abs(means - 12.0) < 0.1)
    assert np.all(status[res.time_s > 7.0] == "ok")


# ------------------------------------------------------------------------------------- parts
@given(kp=st.floats(0.0, 0.2), ki=st.floats(0.0, 20.0), kd=st.floats(0.0, 0.005),
       b=st.floats(0.0, 1.0), lag=st.floats(0.0, 0.03), chain=st.floats(0.0, 0.05),
       y=st.floats(5.0, 20.0), r=st.floats(5.0, 20.0), u_in=st.floats(1.0, 6.0),
       u_out=st.floats(-2.0, 3.0))
@settings(max_examples=examples(30), deadline=None)
def test_bumpless_start_for_any_settings(kp, ki, kd, b, lag, chain, y, r, u_in, u_out):
    cfg = PIDConfig(kp_V_per_N=kp, ki_V_per_N_s=ki, kd_V_s_per_N=kd, setpoint_weight=b,
                    static_gain_N_per_V=G, preview_steps=7, loop_delay_periods=2,
                    dominant_lag_s=lag, chain_filter_s=chain)
    ctrl = PIDController(cfg)
    history_u = np.array([[3.0, 0.0], [u_in, u_out]])
    ctrl.reset(np.array([[y - 1.0, y], [y, y + 0.5]]), history_u)
    ramp = r + 0.3 * np.arange(1, 8)[:, None] * np.ones(2)
    u = ctrl.step(np.array([y + 0.2, y - 0.1]), ramp)
    np.testing.assert_allclose(u, history_u[-1], atol=1e-12)


def test_setpoint_weight_scales_the_proportional_kick():
    def kick(b: float) -> np.ndarray:
        ctrl = PIDController(PIDConfig(kp_V_per_N=0.1, ki_V_per_N_s=2.0, setpoint_weight=b))
        ctrl.reset(np.full((2, 2), 10.0), np.full((2, 2), 1.0))
        ctrl.step(np.full(2, 10.0), np.full((1, 2), 10.0))
        return ctrl.step(np.full(2, 10.0), np.full((1, 2), 12.0)) - 1.0

    np.testing.assert_allclose(kick(0.0), 2.0 * 0.01 * 2.0)  # the integral's share only
    np.testing.assert_allclose(kick(1.0), (0.1 + 2.0 * 0.01) * 2.0)
    np.testing.assert_allclose(kick(0.5), (0.05 + 2.0 * 0.01) * 2.0)


@given(lead_delay=st.integers(1, 3), lag=st.floats(0.0, 0.03),
       tau=st.floats(0.005, 0.05), seed=st.integers(0, 2**16))
@settings(max_examples=examples(20), deadline=None)
def test_chain_inverse_undoes_a_first_order_filter(lead_delay, lag, tau, seed):
    # x(k) through the sensor filter y(k) = a y(k-1) + (1 - a) x(k) gives back r(k + L):
    # the feedforward's reference is that the filter makes the reading show it
    cfg = PIDConfig(static_gain_N_per_V=G, preview_steps=7, loop_delay_periods=lead_delay,
                    dominant_lag_s=lag, chain_filter_s=tau)
    ctrl = PIDController(cfg)
    r = 12.0 + np.cumsum(np.random.default_rng(seed).normal(0.0, 0.3, (60, 2)), axis=0)
    a = math.exp(-cfg.control_period_s / tau)
    lead = cfg.lead_periods

    def shifted(k: int) -> np.ndarray:  # r(k + L), linear between samples
        i = int(math.floor(k + lead + 1e-9))
        f = k + lead - i
        return r[i] if f < 1e-12 else (1 - f) * r[i] + f * r[i + 1]

    filtered = shifted(0)
    for k in range(1, 40):
        x = ctrl.feedforward_reference_N(r[k], r[k + 1: k + 8])
        filtered = a * filtered + (1.0 - a) * x
        np.testing.assert_allclose(filtered, shifted(k), atol=1e-9)


def test_a_lead_between_samples_reads_the_reference_between_them():
    cfg = PIDConfig(static_gain_N_per_V=G, preview_steps=3, loop_delay_periods=1,
                    dominant_lag_s=0.005)
    ctrl = PIDController(cfg)
    preview = np.array([[1.0, 2.0], [3.0, 6.0], [5.0, 10.0]])
    np.testing.assert_allclose(ctrl.feedforward_reference_N(np.zeros(2), preview), [2.0, 4.0])
    with pytest.raises(InputError, match="reference_future_N"):
        ctrl.feedforward_reference_N(np.zeros(2), preview[:1])


@pytest.mark.parametrize("settings_, name", [
    ({"setpoint_weight": 1.5}, "setpoint_weight"),
    ({"setpoint_weight": (0.5, -0.1)}, "setpoint_weight"),
    ({"setpoint_weight": "half"}, "setpoint_weight"),
    ({"preview_steps": 0}, "preview_steps"),
    ({"preview_steps": 2.5}, "preview_steps"),
    ({"loop_delay_periods": 0}, "loop_delay_periods"),
    ({"dominant_lag_s": -0.01}, "dominant_lag_s"),
    ({"dominant_lag_s": float("nan")}, "dominant_lag_s"),
    ({"chain_filter_s": 2.0}, "chain_filter_s"),
    ({"static_gain_N_per_V": ((1.0, 2.0), (2.0, 4.0))}, "static_gain_N_per_V"),
    ({"static_gain_N_per_V": G, "preview_steps": 2, "loop_delay_periods": 2,
      "dominant_lag_s": 0.015}, "preview_steps"),
])
def test_bad_settings_are_refused_by_name(settings_, name):
    with pytest.raises(InputError, match=name):
        PIDConfig(**settings_)
    with pytest.raises(InputError, match=name):
        make_controller("pid-2dof", config=dict(settings_))


def test_a_preview_shorter_than_the_lead_is_refused():
    ctrl = make_controller("pid-2dof")
    ctrl.reset(np.full((2, 2), 12.0), np.tile([4.75, 1.0], (2, 1)))
    rows = ctrl.config.lead_rows
    with pytest.raises(InputError, match="reference_future"):
        ctrl.step(np.full(2, 12.0), np.full((rows - 1, 2), 12.0) if rows > 1 else np.zeros((0, 2)))


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
def test_pid_2dof_conforms_to_the_controller_protocol(variant):
    params = resolve_plant(variant)
    check_controller(PIDController(_config(variant, "pid-2dof"), name="pid-2dof"),
                     plant=FlexurePrinterTwin(params, seed=0))
