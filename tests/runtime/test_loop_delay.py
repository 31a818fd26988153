"""The loop delay measured every period, the design delay, its fault rule, and the windowed
tracking-loss rule (a limit cycle across the set point is caught), on simulated clocks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexmpc.cli._common import load_plant_params
from flexmpc.control import ConstantController
from flexmpc.control.registry import make_controller
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime import (
    InlineCall,
    Runner,
    SimulatedClock,
    SimulatedMachine,
    State,
    Supervisor,
    SupervisorConfig,
)
from flexmpc.runtime.engagement import EngagementConfig
from flexmpc.runtime.loop_delay import LoopDelayWatch, LoopDelayWindow, measured_delay
from flexmpc.runtime.outcome import run_outcome
from flexmpc.runtime.seq import SEQ_MODULUS, next_seq, serial_ahead, serial_diff
from flexmpc.runtime.tracking import TrackingWindow
from flexmpc.sim import ConstantReference
from flexmpc.sim.references import make_reference

LIMITS_V = np.array([[0.0, 7.0], [-3.0, 4.0]])
T = 0.01
U32 = st.integers(0, SEQ_MODULUS - 1)


# ----------------------------------------------------------------------------- counters
@given(U32)
def test_the_next_counter_is_ahead_and_a_counter_is_not_ahead_of_itself(a):
    assert serial_ahead(next_seq(a), a)
    assert not serial_ahead(a, a)
    assert serial_diff(next_seq(a), a) == 1


@given(U32, st.integers(1, 2**31 - 1))
def test_serial_order_is_antisymmetric_across_the_wrap(a, k):
    b = (a + k) % SEQ_MODULUS
    assert serial_ahead(b, a) and not serial_ahead(a, b)
    assert serial_diff(b, a) == k and serial_diff(a, b) == -k


def test_an_older_counter_is_not_ahead():
    assert not serial_ahead(50, 100)  # the replay of the hardening issue
    assert serial_ahead(3, SEQ_MODULUS - 2)  # across the wrap


# ------------------------------------------------------------------ the delay, measured
def _run_twin(params, *, controller=None, reference=None, duration_s=2.0, design=None,
              config=None, seed=0):
    twin = FlexurePrinterTwin(params, seed=seed)
    clock = SimulatedClock()
    ctrl = controller or ConstantController([4.75, 1.0])
    sup = Supervisor(ctrl, twin.input_limits_V, twin.control_period_s,
                     config=config or SupervisorConfig(tracking_loss=False),
                     call=InlineCall(clock.now), timer=clock.now,
                     fallback=make_controller("pid", input_limits_V=twin.input_limits_V,
                                              control_period_s=T))
    ref = reference or ConstantReference(tuple(float(v) for v in twin.reset(seed=seed)),
                                         duration_s=1e6)
    runner = Runner(SimulatedMachine(twin, seed=seed), sup, ref, clock=clock,
                    design_delay_periods=design)
    return runner.run(duration_s)


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
@pytest.mark.parametrize("extra", [0, 1, 2])
def test_every_period_measures_the_twins_delay(variant, extra):
    p = load_plant_params(variant)
    p = dataclasses.replace(p, command_delay_periods=p.command_delay_periods + extra)
    d = 1 + p.command_delay_periods
    res = _run_twin(p, duration_s=1.0)
    ld = res.summary["loop_delay_periods"]
    assert ld["design_periods"] == d and ld["design_source"] == "measured at start"
    hist = ld["histogram"]
    # the first d readings show no command yet; every later one shows the one d periods back
    assert hist.get("unknown", 0) == d and hist[str(d)] == res.summary["periods"] - d
    assert set(hist) == {str(d), "unknown"}


def test_a_model_of_another_delay_is_refused_at_once_with_status_2():
    p = load_plant_params("calibrated")  # d = 2
    res = _run_twin(p, design=1, duration_s=2.0)
    s = res.summary
    ld = s["loop_delay_periods"]
    assert "measured delay is 2 period(s)" in ld["mismatch"] and "designed for 1" in ld["mismatch"]
    assert s["final_state"] == "SAFE"
    assert s["periods"] - s["liftoff_periods"] <= 10  # stopped within its first measured periods
    assert run_outcome(s, max_rmse_N=0.5)["exit_status"] == 2


def test_measured_delay_needs_both_counters():
    assert measured_delay({}) is None
    assert measured_delay({"command_seq": 7, "applied_command_seq": 0}) is None
    assert measured_delay({"command_seq": 7, "applied_command_seq": 7}) == 1
    assert measured_delay({"command_seq": 1, "applied_command_seq": SEQ_MODULUS - 1}) == 3


# --------------------------------------------------------------------- the window rule
@given(st.lists(st.booleans(), min_size=120, max_size=400))
def test_the_delay_rule_trips_exactly_when_more_than_10_of_the_last_100_are_off(offs):
    w = LoopDelayWatch(2, LoopDelayWindow(100, 10))
    for _ in range(5):
        assert w.update(2) == ""  # establishes the design delay
    hist = []
    for i, off in enumerate(offs):
        cause = w.update(3 if off else 2)
        hist.append(off)
        window = hist[-100:]
        assert bool(cause) == (sum(window) > 10), i
        if cause:
            assert "off the design delay of 2" in cause
            w.clear_window()
            hist.clear()


def _sup(primary=None, fallback=True, config=None):
    prim = primary or make_controller("pid", input_limits_V=LIMITS_V, control_period_s=T)
    fb = make_controller("pid", input_limits_V=LIMITS_V, control_period_s=T) if fallback else None
    clock = SimulatedClock()
    sup = Supervisor(prim, LIMITS_V, T, fallback=fb, config=config or SupervisorConfig(),
                     call=InlineCall(clock.now), timer=clock.now)
    return sup


def test_a_late_loop_goes_degraded_then_fallback_then_safe_with_its_cause():
    sup = _sup(ConstantController([4.75, 1.0]), config=SupervisorConfig(tracking_loss=False))
    y = np.array([13.0, 13.0])
    sup.start(y, np.array([4.75, 1.0]))
    ref = np.full((1, 2), 13.0)
    k = 0
    for k in range(6):
        sup.step(k * T, y, ref, loop_delay_periods=1)
    states = []
    for k in range(6, 400):
        sup.step(k * T, y, ref, loop_delay_periods=2)  # one period late, every period
        states.append(sup.state)
    tr = [(t.from_state, t.to_state) for t in sup.transitions]
    assert (State.RUNNING, State.DEGRADED) in tr and (State.DEGRADED, State.FALLBACK) in tr
    assert tr[-1] == (State.FALLBACK, State.SAFE)
    assert all("loop delay" in t.cause for t in sup.transitions[1:])
    assert sup.fault_counts["loop_delay"] == 2
    # the first trip after 11 late periods; SAFE after 11 more in the fallback
    assert states.index(State.FALLBACK) == 10 and states.index(State.SAFE) == 21


# ----------------------------------------------------------------- tracking on a window
@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=80),
       st.integers(1, 20))
def test_the_window_rms_is_the_rms_of_the_last_errors(errors, n):
    w = TrackingWindow(n)
    out = None
    for e in errors:
        out = w.update(np.array(e))
    e = np.asarray(errors, dtype=float)
    if len(errors) < n:
        assert out is None
    else:
        want = np.mean(e[-n:] ** 2, axis=0)
        # a running sum: exact up to the rounding of the largest square it held
        np.testing.assert_allclose(out**2, want, rtol=1e-9,
                                   atol=1e-12 * max(1.0, float(np.max(e**2))))


def test_the_bad_run_pattern_is_a_fault_within_2_s():
    """The traced bad run: the force swinging between about 0 and 23 N across a 12 N set point
    (it crosses the set point every half cycle, where the old rule reset)."""
    sup = _sup()
    y0 = np.array([12.0, 12.0])
    sup.start(y0, np.array([4.75, 1.0]))
    ref = np.full((1, 2), 12.0)
    t_start = 1.0  # tracking well for 1 s, then the limit cycle
    t_fault = None
    for k in range(500):
        t = k * T
        if t < t_start:
            y = y0 + 0.02 * np.sin(7 * t)
        else:
            # about 1.4 N per period at most: a plausible reading, no spike
            y = 11.5 + 11.5 * np.sin(2 * np.pi * 2.0 * (t - t_start)) * np.ones(2)
        sup.step(t, y, ref)
        if t_fault is None and sup.state is not State.RUNNING:
            t_fault = t
    assert t_fault is not None and t_fault - t_start <= 2.0
    first = sup.transitions[1]
    assert first.to_state is State.DEGRADED and first.cause.startswith("tracking loss")
    assert sup.fault_counts["tracking_loss"] >= 1


def test_a_limit_cycle_of_the_fallback_too_is_safe():
    sup = _sup()
    y0 = np.array([12.0, 12.0])
    sup.start(y0, np.array([4.75, 1.0]))
    ref = np.full((1, 2), 12.0)
    for k in range(400):
        y = 12.0 + 3.0 * np.sign(np.sin(2 * np.pi * 4.0 * k * T)) * np.ones(2)
        sup.step(k * T, y, ref)
    tos = [t.to_state for t in sup.transitions]
    assert State.FALLBACK in tos and tos[-1] is State.SAFE
    assert "the fallback did not help" in sup.transitions[-1].cause


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
@pytest.mark.parametrize("reference", ["step", "ramp", "sine", "constant"])
def test_tracking_loss_never_trips_on_nominal_runs_at_the_design_delay(variant, reference):
    """The registry's PID (tuned per twin) under the supervisor with engagement, as `run` does
    it, five seeds: no tracking-loss fault and no delay fault."""
    p = load_plant_params(variant)
    ref = make_reference(reference)
    eng = EngagementConfig(handover_N=9.0, liftoff_N=9.0)
    for seed in range(5):
        pid = make_controller("pid", input_limits_V=LIMITS_V, control_period_s=T)
        res = _run_twin(p, controller=pid, reference=ref, seed=seed, duration_s=12.0,
                        config=SupervisorConfig(engagement=eng))
        s = res.summary
        assert "tracking_loss" not in s["fault_counts"], (seed, s["transitions"])
        assert "loop_delay" not in s["fault_counts"], (seed, s["transitions"])
        assert s["loop_delay_periods"]["design_periods"] == 1 + p.command_delay_periods
        assert run_outcome(s, max_rmse_N=0.5)["exit_status"] == 0, (seed, s["outcome"]
                                                                    if "outcome" in s else s)


@pytest.fixture(scope="module")
def models():
    """The default controller's models, one per twin (small, quick fits)."""
    from flexmpc.ident import NarxConfig, identify_on_plant

    out = {}
    for variant, lags in (("fast", 2), ("calibrated", 4)):
        res = identify_on_plant(FlexurePrinterTwin(load_plant_params(variant), seed=0),
                                n_samples=8000, seed=0,
                                config=NarxConfig(n_y=lags, n_u=lags, max_iter=60, restarts=1,
                                                  seed=0))
        out[variant] = res.model
    return out


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
def test_the_default_controller_never_trips_on_nominal_runs_at_the_design_delay(models, variant):
    """``adaptive`` with its twin's model, under the supervisor with engagement, step, ramp,
    sine and constant, five seeds: no tracking-loss or delay fault, exit status 0."""
    p = load_plant_params(variant)
    net = models[variant]
    assert net.metadata_["loop_delay_periods"] == 1 + p.command_delay_periods
    eng = EngagementConfig(handover_N=9.0, liftoff_N=9.0)
    for reference in ("step", "ramp", "sine", "constant"):
        for seed in range(5):
            ctrl = make_controller("adaptive", model=net, input_limits_V=LIMITS_V,
                                   control_period_s=T,
                                   loop_delay_periods=1 + p.command_delay_periods)
            res = _run_twin(p, controller=ctrl, reference=make_reference(reference), seed=seed,
                            duration_s=12.0, design=net.metadata_["loop_delay_periods"],
                            config=SupervisorConfig(engagement=eng))
            s = res.summary
            assert "tracking_loss" not in s["fault_counts"], (reference, seed, s["transitions"])
            assert "loop_delay" not in s["fault_counts"], (reference, seed)
            assert run_outcome(s, max_rmse_N=0.5)["exit_status"] == 0, (reference, seed)
