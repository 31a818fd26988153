"""The supervisor's period decision and its transition table."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from tests.runtime.conftest import PI

from flexmpc.control.registry import make_controller
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime import SimulatedMachine, Supervisor, SupervisorConfig
from flexmpc.runtime.decision import TRANSITIONS, EngagementRecord, PeriodDecision, State
from flexmpc.runtime.engagement import EngagementConfig


def test_every_state_has_a_row_and_safe_is_reachable_from_every_state():
    assert set(TRANSITIONS) == set(State)
    for s, targets in TRANSITIONS.items():
        assert State.SAFE in targets, s
    # only arming leaves SAFE and DISARMED: to a driving state or the approach
    assert TRANSITIONS[State.SAFE] - {State.SAFE, State.DISARMED} == {State.RUNNING,
                                                                        State.APPROACH}


def test_a_transition_outside_the_table_is_a_defect_not_a_state():
    sup = Supervisor(PI(), [[0, 7], [-3, 4]], 0.01)
    sup.start(np.array([12.0, 12.0]), np.array([4.75, 1.0]), armed=False)
    with pytest.raises(RuntimeError, match="no transition DISARMED -> LIFTOFF"):
        sup._set_state(0.0, State.LIFTOFF, "test")
    assert sup.state is State.DISARMED


def _engaged_run(periods: int):
    """A supervised run with engagement on the twin; the decisions and the supervisor."""
    twin = FlexurePrinterTwin(seed=0)
    m = SimulatedMachine(twin, seed=0)
    cfg = SupervisorConfig(engagement=EngagementConfig())
    opts = {"input_limits_V": twin.input_limits_V, "control_period_s": twin.control_period_s}
    sup = Supervisor(make_controller("pid", **opts), twin.input_limits_V,
                     twin.control_period_s, config=cfg)
    sup.start(m.read()[0] if m.connect() is not None else None, m.initial_command_V)
    out = []
    for k in range(periods):
        y, _ = m.read()
        d = sup.step(k * 0.01, y, np.full((1, 2), 12.0))
        m.write(d.command_V)
        out.append(d)
    return out, sup


def test_the_decisions_carry_the_run_engagement_and_all_transitions_once():
    decisions, sup = _engaged_run(600)
    seen = [tr for d in decisions for tr in d.transitions]
    assert seen == sup.transitions  # the start's own transition comes with period 0
    states = [d.state for d in decisions]
    assert states[0] is State.APPROACH and states[-1] is State.RUNNING
    engaged = np.array([d.engaged for d in decisions])
    first = int(np.argmax(engaged))
    rec = sup.engagement_record
    assert isinstance(rec, EngagementRecord) and rec.engaged
    # engaged from the period the set point reached the reference, and on
    assert decisions[first].engaged and not engaged[:first].any() and engaged[first:].all()
    assert rec.engaged_s == pytest.approx(first * 0.01)
    assert rec.handover_s < rec.engaged_s
    js = rec.to_dict()
    assert js["engagement_time_s"] == pytest.approx(rec.engaged_s - rec.armed_s)
    assert list(js)[:3] == ["armed_s", "contact_s", "touchdown_overshoot_N"]
    # the approach's set point is the hand-over force; a driving controller's the reference
    assert decisions[0].source == "approach"
    assert decisions[0].setpoint_N == pytest.approx([EngagementConfig().handover_N] * 2)
    assert decisions[-1].source == "primary"
    assert decisions[-1].setpoint_N == pytest.approx([12.0, 12.0])


def test_a_decision_is_frozen():
    decisions, _ = _engaged_run(2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        decisions[0].state = State.SAFE  # type: ignore[misc]
    assert isinstance(decisions[0], PeriodDecision)
