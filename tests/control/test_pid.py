"""PID: bumpless start, limits, anti-windup, derivative on the measurement, tuning method."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.control import PIDConfig, PIDController
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.tuning.pid import StepModel, simc_config, step_test


def loop(ctrl, gain_N_per_V, r_N, n, u0=1.0, y0=0.0):
    """Static plant y = gain * u (one period delay) per end; returns y, u of shape (n, 2)."""
    ctrl.reset(np.full((2, 2), y0), np.full((2, 2), u0))
    y = np.full(2, y0)
    ys, us = [], []
    for _ in range(n):
        u = ctrl.step(y, np.full((1, 2), r_N))
        ys.append(y)
        us.append(u)
        y = gain_N_per_V * u
    return np.array(ys), np.array(us)


def test_bumpless_start_repeats_the_last_command():
    ctrl = PIDController(PIDConfig(kp_V_per_N=0.5, ki_V_per_N_s=5.0, kd_V_s_per_N=0.01))
    ctrl.reset(np.full((3, 2), 10.0), np.tile([4.2, 1.1], (3, 1)))
    u = ctrl.step(np.array([10.0, 10.0]), np.full((1, 2), 12.0))
    np.testing.assert_allclose(u, [4.2, 1.1])


def test_integral_action_removes_the_offset():
    ctrl = PIDController(PIDConfig(ki_V_per_N_s=10.0, kp_V_per_N=0.05))
    y, _ = loop(ctrl, 4.0, 12.0, 400)
    np.testing.assert_allclose(y[-1], 12.0, atol=1e-6)


def test_output_limits_and_anti_windup():
    cfg = PIDConfig(ki_V_per_N_s=10.0, input_limits_V=((0.0, 2.0), (0.0, 2.0)))
    ctrl = PIDController(cfg)
    _, u = loop(ctrl, 4.0, 100.0, 300)  # unreachable: saturates
    assert np.all(u <= 2.0) and np.all(u >= 0.0)
    assert ctrl.last_info.status == "saturated"
    # back-calculation keeps the integrator near the limit: leaving saturation is immediate
    y = np.full(2, 8.0)
    u_after = [ctrl.step(y, np.full((1, 2), 4.0)) for _ in range(5)]
    assert np.all(u_after[2] < 2.0)


def test_derivative_acts_on_the_measurement_not_the_reference():
    cfg = PIDConfig(kp_V_per_N=0.0, ki_V_per_N_s=1e-9, kd_V_s_per_N=0.05)
    ctrl = PIDController(cfg)
    ctrl.reset(np.full((2, 2), 10.0), np.full((2, 2), 1.0))
    ctrl.step(np.full(2, 10.0), np.full((1, 2), 10.0))
    u_ref_step = ctrl.step(np.full(2, 10.0), np.full((1, 2), 15.0))  # reference jumps
    np.testing.assert_allclose(u_ref_step, 1.0, atol=1e-6)
    u_meas_step = ctrl.step(np.full(2, 11.0), np.full((1, 2), 15.0))  # measurement rises
    assert np.all(u_meas_step < 1.0)


@pytest.mark.parametrize("bad", [np.array([np.nan, 1.0]), np.zeros(3)])
def test_bad_measurement_is_refused(bad):
    ctrl = PIDController()
    ctrl.reset(np.zeros((2, 2)), np.ones((2, 2)))
    with pytest.raises(InputError, match="y_measured"):
        ctrl.step(bad, np.ones((1, 2)))


def test_bad_gains_are_refused():
    with pytest.raises(InputError, match="ki_V_per_N_s"):
        PIDConfig(ki_V_per_N_s=(-1.0, 1.0))
    with pytest.raises(InputError, match="tracking_time_s"):
        PIDConfig(tracking_time_s=0.0)


def test_simc_rules():
    m = StepModel(gain_N_per_V=np.array([4.0, 5.0]), time_constant_s=np.array([0.1, 0.0]),
                  dead_time_s=np.array([0.015, 0.015]))
    cfg = simc_config(m, 0.01)
    np.testing.assert_allclose(cfg.ki_V_per_N_s, 1.0 / (np.array([4.0, 5.0]) * 0.025))
    np.testing.assert_allclose(cfg.kp_V_per_N, [0.1 / (4.0 * 0.025), 0.0])


def test_step_test_finds_the_twin_gains():
    m = step_test(FlexurePrinterTwin(seed=0), repeats=2)
    assert np.all((m.gain_N_per_V > 3.0) & (m.gain_N_per_V < 6.0))
    assert np.all(m.time_constant_s < 0.05)


def test_integral_acts_on_the_current_error_in_the_same_period():
    """u(k) includes ki T e(k): with kp = 0 a step in e moves u in the period it appears."""
    cfg = PIDConfig(kp_V_per_N=0.0, ki_V_per_N_s=(8.0, 12.0))
    ctrl = PIDController(cfg)
    ctrl.reset(np.full((2, 2), 10.0), np.tile([4.0, 1.0], (2, 1)))
    u0 = ctrl.step(np.full(2, 10.0), np.full((1, 2), 10.0))
    np.testing.assert_allclose(u0, [4.0, 1.0])
    u1 = ctrl.step(np.full(2, 10.0), np.full((1, 2), 11.5))  # e jumps to 1.5 N
    np.testing.assert_allclose(u1 - u0, np.array([8.0, 12.0]) * 0.01 * 1.5)


@pytest.mark.parametrize("kp,ki,kd", [(0.0, 5.0, 0.0), (0.3, 12.0, 0.004), (1.0, 0.5, 0.0)])
def test_bumpless_start_for_any_gains_and_feedforward(kp, ki, kd):
    g = ((4.6, 1.7), (1.6, 4.7))
    for gain in (None, g):
        ctrl = PIDController(PIDConfig(kp_V_per_N=kp, ki_V_per_N_s=ki, kd_V_s_per_N=kd,
                                       static_gain_N_per_V=gain))
        ctrl.reset(np.tile([11.0, 12.5], (3, 1)), np.tile([4.2, 1.1], (3, 1)))
        u = ctrl.step(np.array([11.0, 12.5]), np.full((1, 2), 13.0))
        np.testing.assert_allclose(u, [4.2, 1.1])


def coupled_loop(ctrl, ramp_N, gain, offset_N, u0):
    """Static coupled plant y(k+1) = G u(k) + offset; returns the errors y(k+1) - r(k+1)."""
    y = gain @ u0 + offset_N
    ctrl.reset(np.tile(y, (2, 1)), np.tile(u0, (2, 1)))
    errs = []
    for k in range(len(ramp_N) - 1):
        u = ctrl.step(y, np.tile(ramp_N[k + 1], (1, 2)))
        y = gain @ u + offset_N
        errs.append(y - ramp_N[k + 1])
    return np.array(errs)


def test_feedforward_tracks_a_ramp_on_its_static_plant_and_feedback_alone_lags():
    gain = np.array([[4.6, 1.7], [1.6, 4.7]])
    offset = np.array([-14.0, -3.0])
    u0 = np.linalg.solve(gain, np.full(2, 11.0) - offset)
    ramp = 11.0 + 0.01 * np.arange(400)  # 1 N/s
    fb = dict(kp_V_per_N=0.02, ki_V_per_N_s=2.0)
    e_ff = coupled_loop(PIDController(PIDConfig(**fb, static_gain_N_per_V=tuple(
        map(tuple, gain)))), ramp, gain, offset, u0)
    e_fb = coupled_loop(PIDController(PIDConfig(**fb)), ramp, gain, offset, u0)
    assert np.max(np.abs(e_ff[-100:])) < 1e-6  # exact: the inverse static gain
    assert np.min(np.abs(e_fb[-100:])) > 1e-3  # integral feedback alone lags a ramp


def test_singular_static_gain_is_refused():
    with pytest.raises(InputError, match="static_gain_N_per_V"):
        PIDConfig(static_gain_N_per_V=((1.0, 2.0), (2.0, 4.0)))
    with pytest.raises(InputError, match="static_gain_N_per_V"):
        PIDConfig(static_gain_N_per_V=((1.0, 2.0),))
