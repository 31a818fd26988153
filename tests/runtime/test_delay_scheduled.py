"""A PID whose gains follow the loop delay the run measures (a machine whose delay is not known
before the run): on the calibrated twin (d = 2) it drives exactly as the PID built with the
calibrated gains from the start."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.control.registry import make_controller
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.spec import resolve_plant
from flexmpc.runtime import (
    InlineCall,
    Runner,
    SimulatedClock,
    SimulatedMachine,
    Supervisor,
    SupervisorConfig,
)
from flexmpc.runtime.delay_scheduled import DelayScheduled
from flexmpc.runtime.engagement import EngagementConfig
from flexmpc.sim import StepReference
from flexmpc.tuning.pid_tuner import gains_for_loop_delay, pid_configs_for_loop


def _pid(name, d):
    twin = FlexurePrinterTwin(resolve_plant("calibrated"))
    return make_controller(name, config=pid_configs_for_loop(d).get(name),
                           input_limits_V=twin.input_limits_V,
                           control_period_s=twin.control_period_s)


def _run(primary, fallback, seed=0):
    twin = FlexurePrinterTwin(resolve_plant("calibrated"), seed=seed)
    clock = SimulatedClock()
    sup = Supervisor(primary, twin.input_limits_V, twin.control_period_s, fallback=fallback,
                     config=SupervisorConfig(engagement=EngagementConfig()),
                     call=InlineCall(clock.now), timer=clock.now)
    ref = StepReference(levels_N=(12.0, 12.5, 12.0, 12.5), hold_s=1.5)
    runner = Runner(SimulatedMachine(twin, seed=seed), sup, ref, clock=clock, keep_trace=True)
    return runner.run(8.0)


def _scheduled(name):
    return DelayScheduled(lambda d: _pid(name, d),
                          label=lambda d: gains_for_loop_delay(d) or "registry")


@pytest.mark.parametrize("seed", [0, 3])
def test_the_gains_follow_the_measured_delay_before_the_hand_over(seed):
    prim, fb = _scheduled("pid"), _scheduled("pid")
    res = _run(prim, fb, seed)
    ref = _run(_pid("pid", 2), _pid("pid", 2), seed)
    assert prim.settings_label == fb.settings_label == "calibrated"
    notes = [t.cause for t in res.transitions if t.from_state == t.to_state]
    assert any("primary: the settings for a loop delay of 2" in n for n in notes)
    # the switch is made before the hand-over: the run is the calibrated gains' run
    np.testing.assert_array_equal(res.u_V, ref.u_V)
    # and better than the fast twin's gains (tuned at d = 1) on this loop, by their margin
    fast = _run(_pid("pid", 1), _pid("pid", 1), seed)
    assert max(res.summary["rmse_setpoint_engaged_N"]) \
        < 0.85 * max(fast.summary["rmse_setpoint_engaged_N"])


def test_a_switch_while_driving_starts_the_new_gains_from_the_history():
    s = _scheduled("pid")
    y = np.full((4, 2), 12.0)
    u = np.tile([4.7, 1.1], (4, 1))
    s.reset(y, u)
    assert s.set_loop_delay(2, y, u) and s.settings_label == "calibrated"
    # bumpless: at zero error the new PID's first command is the last command applied
    np.testing.assert_allclose(s.step(np.array([12.0, 12.0]), np.full((1, 2), 12.0)),
                               [4.7, 1.1], atol=1e-9)
    assert not s.set_loop_delay(2, y, u)  # once
    # no finite history while driving: the gains stay as they are
    t = _scheduled("pid")
    t.reset(y, u)
    assert not t.set_loop_delay(2, np.full((4, 2), np.nan), u)
    assert t.settings_label == "registry"


def test_the_fast_twins_delay_keeps_the_registry_gains():
    s = _scheduled("pid")
    assert not s.set_loop_delay(1, np.zeros((0, 2)), np.zeros((0, 2)))
    assert s.settings_label == "registry"
