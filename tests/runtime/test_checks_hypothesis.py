"""The measurement and command checks under arbitrary floats (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.conftest import examples

from flexmpc.control import ConstantController
from flexmpc.runtime import (
    MeasurementLimits,
    State,
    Supervisor,
    SupervisorConfig,
    check_measurement,
    limit_command,
)

LIMITS = MeasurementLimits()
LIM_V = np.array([[0.0, 7.0], [-3.0, 4.0]])
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
pair = st.tuples(any_float, any_float)


def _expected_ok(y, prev):
    lo, hi = LIMITS.range_N
    if not all(math.isfinite(v) for v in y):
        return False
    if not all(lo <= v <= hi for v in y):
        return False
    if prev is not None and any(abs(a - b) > LIMITS.max_change_N for a, b in zip(y, prev, strict=True)):
        return False
    return abs(y[0] - y[1]) <= LIMITS.max_imbalance_N


@given(y=pair, prev=st.one_of(st.none(), st.tuples(
    st.floats(-5, 60), st.floats(-5, 60))))
@settings(max_examples=examples(400), deadline=None)
def test_check_measurement_accepts_exactly_the_plausible_readings(y, prev):
    verdict = check_measurement(np.array(y), None if prev is None else np.array(prev), LIMITS)
    assert isinstance(verdict, str)
    assert (verdict == "") == _expected_ok(y, prev)
    if not all(math.isfinite(v) for v in y):
        assert "not finite" in verdict


@given(u=st.tuples(st.floats(-1e300, 1e300), st.floats(-1e300, 1e300)),
       last=st.tuples(st.floats(0, 7), st.floats(-3, 4)))
@settings(max_examples=examples(300), deadline=None)
def test_limit_command_stays_within_limits_and_rate(u, last):
    step = np.array([0.5, 0.5])
    out = limit_command(np.array(u), np.array(last), LIM_V, step)
    assert np.all(np.isfinite(out))
    assert np.all(out >= LIM_V[:, 0]) and np.all(out <= LIM_V[:, 1])
    assert np.all(np.abs(out - np.array(last)) <= step + 1e-12)


class _Echo:
    """A controller that returns whatever it is told to (arbitrary floats too)."""

    preview_steps = 1

    def __init__(self, outputs):
        self.outputs = list(outputs)
        self.last_info = ConstantController([1.0, 1.0]).last_info

    def reset(self, y_past, u_past):
        pass

    def step(self, y, r):
        return np.array(self.outputs.pop(0) if self.outputs else (4.75, 1.0))


@given(readings=st.lists(pair, min_size=1, max_size=60),
       outputs=st.lists(pair, min_size=0, max_size=60))
@settings(max_examples=examples(150), deadline=None)
def test_supervisor_commands_are_always_safe(readings, outputs):
    sup = Supervisor(_Echo(outputs), LIM_V, 0.01, config=SupervisorConfig())
    sup.start(np.array([13.0, 13.0]), np.array([4.75, 1.0]))
    last = np.array([4.75, 1.0])
    reported = list(sup.decision_without_step().transitions)  # those of the start
    for k, y in enumerate(readings):
        d = sup.step(k * 0.01, np.array(y), np.full((1, 2), 12.0))
        u = d.command_V
        reported += d.transitions
        assert d.state is sup.state
        assert d.rejected or _expected_ok(y, None)  # an implausible reading is never used
        assert u.shape == (2,) and np.all(np.isfinite(u))
        assert np.all(u >= LIM_V[:, 0]) and np.all(u <= LIM_V[:, 1])
        assert np.all(np.abs(u - last) <= sup.max_step_V + 1e-12)
        last = u
        if not _expected_ok(y, None):
            assert sup.state is not State.RUNNING
    # the decisions hand out every transition once, in order
    assert reported == sup.transitions
    # every transition has a cause, and SAFE is never left without arm()
    seen_safe = False
    for tr in sup.transitions[1:]:
        assert tr.cause
        if seen_safe:
            raise AssertionError(f"left SAFE by itself: {tr}")
        seen_safe = tr.to_state is State.SAFE
