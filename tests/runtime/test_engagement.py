"""Touchdown, hand-over, lift-off, loss of contact, tracking loss and the aligned history, on the
twin in simulated time."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.control.registry import make_controller
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.runtime import (
    InlineCall,
    Runner,
    SimulatedClock,
    SimulatedMachine,
    State,
    Supervisor,
    SupervisorConfig,
)
from flexmpc.runtime.engagement import EngagementConfig, SetpointShaper
from flexmpc.runtime.faults import Fault, FaultyMachine, RecordingMachine
from flexmpc.sim import ConstantReference

RETRACT = np.array([0.0, -2.0])


def _run(duration_s, *, params=None, engagement=None, primary="pid", faults=(), on_period=None,
         config_kw=None, reference=None, fallback="pid"):
    twin = FlexurePrinterTwin(params, seed=0)
    clock = SimulatedClock()
    rec = RecordingMachine(FaultyMachine(SimulatedMachine(twin, seed=0, start_V=RETRACT), faults),
                           timer=clock.now)
    opts = {"input_limits_V": twin.input_limits_V, "control_period_s": 0.01}
    ctrl = primary if not isinstance(primary, str) else make_controller(primary, **opts)
    fb = make_controller(fallback, **opts) if fallback else None
    cfg = SupervisorConfig(engagement=engagement or EngagementConfig(), **(config_kw or {}))
    sup = Supervisor(ctrl, twin.input_limits_V, 0.01, fallback=fb, config=cfg,
                     call=InlineCall(clock.now), timer=clock.now)
    runner = Runner(rec, sup, reference or ConstantReference(12.0, duration_s=1e6), clock=clock,
                    on_period=on_period)
    return runner.run(duration_s), rec, twin


@pytest.mark.parametrize("misalignment_mm", [(0.0, 0.0), (0.0, 0.05), (0.05, 0.0)])
def test_touchdown_each_end_holds_until_the_other_touches(misalignment_mm):
    """A tilted roller: the end that touches first holds near the contact force (never
    overloaded) until the other touches; then a bumpless hand-over and a limited set-point ramp."""
    eng = EngagementConfig()
    res, rec, _ = _run(6.0, params=PlantParams(misalignment_mm=misalignment_mm), engagement=eng)
    s = res.summary
    e = s["engagement"]
    c0, c1 = e["contact_s"]
    assert c0 is not None and c1 is not None
    first, second = (0, 1) if c0 <= c1 else (1, 0)
    t = res.time_s
    between = (t >= min(c0, c1) + 0.1) & (t < max(c0, c1))
    if between.any():  # the first end is held near the contact force while the other approaches
        assert res.y_N[between, first].max() < eng.contact_N + 1.0
    assert max(e["touchdown_overshoot_N"]) < 1.0
    # the hand-over is bumpless: no command jump beyond the approach rate at hand-over
    k = int(round(e["handover_s"] / 0.01))
    u = np.asarray(rec.commands_V)
    assert np.abs(u[k + 1] - u[k]).max() < 0.1
    # the set point never moves faster than the set-point rate
    sp_rate = eng.setpoint_rate_N_per_s * 0.01
    n_run = s["periods"] - s["liftoff_periods"]
    engaged = res.y_N[:n_run][t[:n_run] >= e["engaged_s"]]
    assert np.abs(engaged.mean(axis=0) - 12.0).max() < 0.1
    assert e["engagement_time_s"] == pytest.approx(e["engaged_s"])
    assert e["engaged_s"] - e["handover_s"] <= (12.0 - 1.0 + 0.5) / (sp_rate / 0.01) + 0.05
    assert s["final_state"] == "DISARMED" and s["stop_cause"] == "run finished"
    assert np.array_equal(u[-1], RETRACT)
    states = [tr["to"] for tr in s["transitions"]]
    assert states == ["APPROACH", "RUNNING", "LIFTOFF", "DISARMED"]
    # RMSE after engagement beside the whole run's (which counts the approach from 0 N)
    assert s["rmse_engaged_N"][0] < 0.1 < s["rmse_N"][0]


def test_lift_off_ramps_the_force_down_before_retracting():
    eng = EngagementConfig(liftoff_N=3.0)
    res, rec, _ = _run(5.0, engagement=eng)
    s = res.summary
    n = s["periods"] - s["liftoff_periods"]
    y_lift = res.y_N[n:]
    # the force comes down through the lift-off set point, not in one retract jump
    assert y_lift.shape[0] > (12.0 - 3.0) / (eng.setpoint_rate_N_per_s * 0.01)
    assert np.any(np.all(np.abs(y_lift - 3.0) < 0.5, axis=1))
    assert s["final_state"] == "DISARMED"
    assert np.array_equal(np.asarray(rec.commands_V)[-1], RETRACT)


def test_web_break_goes_to_safe_with_the_cause():
    """Both forces drop to zero while in contact (the web is gone): SAFE, not a hold."""
    class Broken(SimulatedMachine):
        def read(self):
            y, seq = super().read()
            return (np.array([0.03, -0.03]) if seq > 500 else y), seq

    twin = FlexurePrinterTwin(seed=0)
    clock = SimulatedClock()
    opts = {"input_limits_V": twin.input_limits_V, "control_period_s": 0.01}
    sup = Supervisor(make_controller("pid", **opts), twin.input_limits_V, 0.01,
                     fallback=make_controller("pid", **opts),
                     config=SupervisorConfig(engagement=EngagementConfig()),
                     call=InlineCall(clock.now))
    res = Runner(Broken(twin, seed=0, start_V=RETRACT), sup,
                 ConstantReference(12.0, duration_s=1e6), clock=clock).run(8.0)
    s = res.summary
    assert s["final_state"] == "SAFE"
    cause = [tr["cause"] for tr in s["transitions"] if tr["to"] == "SAFE"][0]
    assert "loss of contact" in cause
    assert s["fault_counts"]["loss_of_contact"] == 1


def test_stroke_limit_reported_by_the_machine_goes_to_safe():
    class Stroke(SimulatedMachine):
        def extras(self):
            out = super().extras()
            if self._seq > 450:
                out["fault"] = "stroke_limit"
            return out

    twin = FlexurePrinterTwin(seed=0)
    clock = SimulatedClock()
    m = Stroke(twin, seed=0, start_V=RETRACT)
    opts = {"input_limits_V": twin.input_limits_V, "control_period_s": 0.01}
    sup = Supervisor(make_controller("pid", **opts), twin.input_limits_V, 0.01,
                     config=SupervisorConfig(engagement=EngagementConfig()),
                     call=InlineCall(clock.now))
    res = Runner(m, sup, ConstantReference(12.0, duration_s=1e6), clock=clock).run(6.0)
    safe = [tr for tr in res.summary["transitions"] if tr["to"] == "SAFE"]
    assert safe and safe[0]["cause"] == "machine fault: stroke_limit"
    assert res.summary["final_state"] == "SAFE"


class _Stuck:
    """A controller that stops controlling at ``t_stuck`` periods: it holds its last command."""

    preview_steps = 1

    def __init__(self, inner, stuck_at):
        self.inner, self.stuck_at, self.k, self.u = inner, stuck_at, 0, None

    @property
    def last_info(self):
        return self.inner.last_info

    def reset(self, y, u):
        self.inner.reset(y, u)

    def step(self, y, r):
        self.k += 1
        if self.k < self.stuck_at or self.u is None:
            self.u = self.inner.step(y, r)
        return self.u - np.array([0.3, 0.3]) if self.k >= self.stuck_at else self.u


def test_tracking_loss_goes_to_fallback_and_stays_until_armed():
    twin = FlexurePrinterTwin(seed=0)
    opts = {"input_limits_V": twin.input_limits_V, "control_period_s": 0.01}
    res, _, _ = _run(9.0, primary=_Stuck(make_controller("pid", **opts), 400))
    s = res.summary
    to = [(tr["from"], tr["to"]) for tr in s["transitions"]]
    assert ("RUNNING", "DEGRADED") in to and ("DEGRADED", "FALLBACK") in to
    cause = [tr["cause"] for tr in s["transitions"] if tr["to"] == "FALLBACK"][0]
    assert cause.startswith("tracking loss")
    t_fb = [tr["time_s"] for tr in s["transitions"] if tr["to"] == "FALLBACK"][0]
    # not before the error has lasted tracking_time_s, and held by the fallback afterwards
    assert t_fb >= 400 * 0.01 + 1.0 - 0.05
    states = res.states[: s["periods"] - s["liftoff_periods"]]
    k_fb = int(round(t_fb / 0.01))
    assert set(states[k_fb + 1:]) == {"FALLBACK"}
    late = res.y_N[k_fb + 150: s["periods"] - s["liftoff_periods"]]
    assert np.abs(late.mean(axis=0) - 12.0).max() < 0.1
    assert s["fault_counts"]["tracking_loss"] == 1


@pytest.mark.parametrize("level_to", [8.0, 16.0, 10.0])
def test_a_set_point_move_is_not_a_tracking_loss(level_to):
    """A step of the reference (shaped at the set-point rate) never fires the tracking loss."""
    from flexmpc.sim.references import StepReference

    ref = StepReference(levels_N=(12.0, level_to, level_to), hold_s=5.0)
    res, _, _ = _run(9.0, reference=ref)
    s = res.summary
    assert "tracking_loss" not in s["fault_counts"]
    assert s["final_state"] == "DISARMED"


def test_setpoint_shaper_preview_is_rate_limited():
    sh = SetpointShaper(10.0, 0.01, np.array([1.0, 1.0]))
    prev = sh.shape(np.full((5, 2), 12.0))
    assert np.allclose(sh.value_N, 1.1)
    assert np.allclose(np.diff(prev[:, 0]), 0.1)
    for _ in range(200):
        sh.shape(np.full((5, 2), 12.0))
    assert sh.reached(np.array([12.0, 12.0])) and not sh.moved


def test_arm_after_a_measurement_fault_resets_with_aligned_history():
    """y and u of the reset rows come from the same periods; arming is refused until
    ``history`` good readings follow the fault; the primary is resynchronised after a fault."""
    twin = FlexurePrinterTwin(seed=0)
    opts = {"input_limits_V": twin.input_limits_V, "control_period_s": 0.01}

    class Spy:
        preview_steps = 1

        def __init__(self):
            self.inner = make_controller("pid", **opts)
            self.resets = []

        @property
        def last_info(self):
            return self.inner.last_info

        def reset(self, y, u):
            self.resets.append((np.array(y), np.array(u)))
            self.inner.reset(y, u)

        def step(self, y, r):
            return self.inner.step(y, r)

    spy = Spy()
    cfg = SupervisorConfig(hold_periods=3)
    sup = Supervisor(spy, twin.input_limits_V, 0.01, config=cfg)
    m = SimulatedMachine(twin, seed=0)
    sup.start(m.read()[0] if m.connect() is not None else None, m.initial_command_V)
    ys, us = [], []
    for k in range(60):
        y = m.read()[0]
        if 20 <= k < 30:
            y = np.array([np.nan, 12.0])
        u = sup.step(k * 0.01, y, np.full((1, 2), 12.0)).command_V
        m.write(u)
        ys.append(y)
        us.append(u)
    assert sup.state is State.SAFE  # 10 bad periods > hold_periods
    # the history rows are (reading, command) of the same period
    yh, uh = sup.history
    assert np.allclose(uh[-1], us[-1]) and np.allclose(yh[-1], ys[-1])
    # arm right after a fault: refused until history good readings in a row
    sup2 = Supervisor(Spy(), twin.input_limits_V, 0.01, config=cfg)
    sup2.start(ys[0], us[0], armed=False)
    for k in range(20, 32):
        sup2.step(k * 0.01, ys[k] if k < 30 else ys[k], np.full((1, 2), 12.0))
    assert not sup2.arm(0.32)  # only 2 good readings since the fault
    for k in range(32, 34):
        sup2.step(k * 0.01, ys[k], np.full((1, 2), 12.0))
    assert sup2.arm(0.34)
    y_reset, u_reset = sup2.primary.resets[-1]
    assert np.all(np.isfinite(y_reset))
    assert np.allclose(y_reset, np.array(ys[30:34]))
    assert np.allclose(u_reset, sup2.history[1])


def test_primary_is_resynchronised_after_a_measurement_fault():
    twin = FlexurePrinterTwin(seed=0)
    clock = SimulatedClock()
    opts = {"input_limits_V": twin.input_limits_V, "control_period_s": 0.01}

    class Count:
        preview_steps = 1

        def __init__(self):
            self.inner = make_controller("pid", **opts)
            self.resets = 0

        @property
        def last_info(self):
            return self.inner.last_info

        def reset(self, y, u):
            self.resets += 1
            self.inner.reset(y, u)

        def step(self, y, r):
            return self.inner.step(y, r)

    ctrl = Count()
    m = FaultyMachine(SimulatedMachine(twin, seed=0), [Fault("nan", 100, 2, cell=0)])
    sup = Supervisor(ctrl, twin.input_limits_V, 0.01, call=InlineCall(clock.now))
    res = Runner(m, sup, ConstantReference(12.0, duration_s=1e6), clock=clock).run(2.0)
    assert ctrl.resets == 2  # at start, and once the history is good again after the fault
    assert res.summary["final_state"] == "DISARMED"
