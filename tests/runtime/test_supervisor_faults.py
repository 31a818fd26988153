"""Fault injection on the twin in simulated time: each fault, the commands sent and the state."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.runtime import State, SupervisorConfig
from flexmpc.runtime.faults import Fault

RETRACT = np.array([0.0, -2.0])
#: Bad periods ridden through by default at 10 ms (``hold_s`` 0.1 s: ten).
HOLD = SupervisorConfig().hold_periods_at(0.01)


def _states_after(h, k):
    return set(h.states[k:])


def _held(h, start, length):
    """Commands of periods start..start+length-1 equal the command before them."""
    u = np.asarray(h.recorder.commands_V)
    return np.all(u[start : start + length] == u[start - 1])


@pytest.mark.parametrize("kind", ["nan", "inf"])
@pytest.mark.parametrize("cell", [0, 1])
def test_transient_nonfinite_on_one_cell_holds_then_recovers(make_harness, check_commands, make_pi,
                                                             kind, cell):
    h = make_harness([Fault(kind, 101, 3, cell)], primary=make_pi())
    h.run(3.0)
    check_commands(h.recorder.commands_V, n_periods=300)
    name = "inner" if cell == 0 else "outer"
    tr = h.transitions()
    assert tr[1] == ("RUNNING", "DEGRADED", f"measurement: {name} not finite")
    assert tr[2][:2] == ("DEGRADED", "RUNNING")
    assert h.states[99] == "RUNNING" and set(h.states[100:103]) == {"DEGRADED"}
    assert _held(h, 100, 3)
    assert h.states[-1] == "RUNNING"
    assert tr[-1] == ("RUNNING", "DISARMED", "run finished")


@pytest.mark.parametrize("kind", ["nan", "inf"])
def test_persistent_nonfinite_on_both_cells_goes_safe_and_stays(make_harness, check_commands, kind):
    h = make_harness([Fault(kind, 101, 60, None)])
    h.run(3.0)
    check_commands(h.recorder.commands_V, n_periods=300)
    tr = h.transitions()
    assert tr[1] == ("RUNNING", "DEGRADED", "measurement: both not finite")
    assert tr[2][:2] == ("DEGRADED", "SAFE") and "both not finite" in tr[2][2]
    k_safe = h.states.index("SAFE")
    assert HOLD == 10
    assert k_safe == 100 + HOLD - 1  # ten bad periods (0.1 s): 100..109
    assert _states_after(h, k_safe) == {"SAFE"}, "the supervisor re-armed by itself"
    u = np.asarray(h.recorder.commands_V)
    assert np.array_equal(u[-1], RETRACT)
    # the ramp to the retract command is no faster than 20 V/s
    steps = np.abs(np.diff(u[k_safe - 1 :], axis=0))
    assert steps.max() <= 0.2 + 1e-9
    assert np.array_equal(u[200], RETRACT)


@pytest.mark.parametrize("cell, name", [(None, "inner"), (1, "outer")])
def test_frozen_sensor_detected_then_safe(make_harness, check_commands, cell, name):
    h = make_harness([Fault("frozen", 101, 150, cell)])
    h.run(3.0)
    check_commands(h.recorder.commands_V, n_periods=300)
    tr = h.transitions()
    assert tr[1] == ("RUNNING", "DEGRADED", f"measurement: {name} frozen")
    assert tr[2][:2] == ("DEGRADED", "SAFE")
    k = h.states.index("DEGRADED")
    assert 100 + 49 <= k <= 100 + 51  # 50 unchanged periods
    assert h.states[-1] == "SAFE"


def test_out_of_range_goes_safe(make_harness, check_commands):
    h = make_harness([Fault("out_of_range", 101, 20, 1, 500.0)])
    h.run(2.0)
    check_commands(h.recorder.commands_V, n_periods=200)
    tr = h.transitions()
    assert tr[1] == ("RUNNING", "DEGRADED", "measurement: outer out of range")
    assert tr[2][:2] == ("DEGRADED", "SAFE")
    assert _states_after(h, 100 + HOLD) == {"SAFE"}


def test_single_spike_is_held_over_and_not_used(make_harness, check_commands, make_pi):
    h = make_harness([Fault("spike", 101, 1, 0, 20.0)], primary=make_pi())
    h.run(2.0)
    check_commands(h.recorder.commands_V, n_periods=200)
    tr = h.transitions()
    assert tr[1] == ("RUNNING", "DEGRADED", "measurement: inner spike")
    assert tr[2][:2] == ("DEGRADED", "RUNNING")
    assert _held(h, 100, 1)
    assert h.states[-1] == "RUNNING"


def test_stale_measurement_counter_goes_safe(make_harness, check_commands):
    h = make_harness([Fault("stale", 101, 50)])
    h.run(2.0)
    check_commands(h.recorder.commands_V, n_periods=200)
    causes = [c for _, _, c in h.transitions()]
    assert causes[1] == "measurement: stale"
    assert h.states[-1] == "SAFE"


def test_solver_nan_transient_recovers(make_harness, check_commands, make_pi):
    h = make_harness([Fault("nan_command", 100, 2)], primary=make_pi())
    h.run(2.0)
    check_commands(h.recorder.commands_V, n_periods=200)
    tr = h.transitions()
    assert tr[1][:2] == ("RUNNING", "DEGRADED") and "non-finite" in tr[1][2]
    assert tr[2][:2] == ("DEGRADED", "RUNNING")
    assert _held(h, 100, 2)


def test_solver_nan_persistent_goes_to_fallback_and_stays(make_harness, check_commands, make_pi):
    fallback = make_pi()
    h = make_harness([Fault("nan_command", 100, 50)], primary=make_pi(), fallback=fallback)
    h.run(3.0)
    check_commands(h.recorder.commands_V, n_periods=300)
    tr = h.transitions()
    assert [t[:2] for t in tr[1:3]] == [("RUNNING", "DEGRADED"), ("DEGRADED", "FALLBACK")]
    k = h.states.index("FALLBACK")
    assert k == 100 + HOLD - 1
    assert fallback.resets == 1
    # the primary works again after period 150, but only an operator can arm it
    assert _states_after(h, k) == {"FALLBACK"}
    y = h.run_y_N[-50:]
    assert np.all(np.abs(y.mean(axis=0) - 12.0) < 1.0), "the fallback does not hold the force"


def test_solver_nan_persistent_without_fallback_goes_safe(make_harness, check_commands):
    h = make_harness([Fault("nan_command", 100, 50)])
    h.run(2.0)
    check_commands(h.recorder.commands_V, n_periods=200)
    assert [t[:2] for t in h.transitions()[1:3]] == [("RUNNING", "DEGRADED"), ("DEGRADED", "SAFE")]
    assert h.states[-1] == "SAFE"


@pytest.mark.parametrize("length, final", [(1, "RUNNING"), (20, "FALLBACK")])
def test_exception_in_controller(make_harness, check_commands, make_pi, length, final):
    h = make_harness([Fault("raise", 100, length)], primary=make_pi(), fallback=make_pi())
    h.run(2.0)
    check_commands(h.recorder.commands_V, n_periods=200)
    tr = h.transitions()
    assert tr[1][:2] == ("RUNNING", "DEGRADED") and "RuntimeError" in tr[1][2]
    assert h.states[-1] == final


def test_failing_fallback_goes_safe(make_harness, check_commands, make_pi):
    from flexmpc.runtime.faults import FaultyController

    bad_fallback = FaultyController(make_pi(), [Fault("raise", 0, 10_000)])
    h = make_harness([Fault("raise", 100, 10_000)], primary=make_pi(), fallback=bad_fallback)
    h.run(2.0)
    check_commands(h.recorder.commands_V, n_periods=200)
    assert [t[1] for t in h.transitions()[1:4]] == ["DEGRADED", "FALLBACK", "SAFE"]
    assert h.states[-1] == "SAFE"


def test_deadline_overrun_in_simulated_time(make_harness, check_commands, make_pi):
    h = make_harness([Fault("overrun", 100, 1, magnitude=0.035)], primary=make_pi())
    h.run(2.0)
    u = h.recorder.commands_V
    check_commands(u)
    tr = h.transitions()
    assert tr[1][:2] == ("RUNNING", "DEGRADED") and "overran its deadline" in tr[1][2]
    assert h.states[-1] == "RUNNING"
    s = h.result.summary
    # the late period is counted; the loop skips the periods it lost instead of bursting
    assert s["missed_deadlines"] == 1 and s["skipped_periods"] == 2
    n = s["periods"] - s["liftoff_periods"]
    ramp = int(np.ceil(np.max(np.abs(u[n - 1] - RETRACT)) / 0.2 - 1e-9))
    assert len(u) == n + ramp + 1 and s["liftoff_periods"] == ramp


@pytest.mark.wallclock  # a real thread overruns on the wall clock (its twin in simulated time: above)
def test_deadline_overrun_threaded_sends_a_command_every_period(check_commands, make_pi):
    """On the wall clock, a step that sleeps 60 ms must not stop the 10 ms commands."""
    from flexmpc.plant import FlexurePrinterTwin
    from flexmpc.runtime import Runner, SimulatedMachine, Supervisor, ThreadedCall, WallClock
    from flexmpc.runtime.faults import FaultyController, RecordingMachine
    from flexmpc.sim import ConstantReference

    twin = FlexurePrinterTwin(seed=0)
    rec = RecordingMachine(SimulatedMachine(twin, seed=0))
    primary = FaultyController(make_pi(), [Fault("overrun", 30, 10, magnitude=0.06)])
    sup = Supervisor(primary, twin.input_limits_V, 0.01, fallback=make_pi(), call=ThreadedCall())
    res = Runner(rec, sup, ConstantReference(12.0), clock=WallClock()).run(1.0)
    check_commands(rec.commands_V)
    s = res.summary
    n = s["periods"] - s["liftoff_periods"]
    ramp = int(np.ceil(np.max(np.abs(rec.commands_V[n - 1] - RETRACT)) / 0.2 - 1e-9))
    assert len(rec.commands_V) == n + ramp + 1
    assert n + s["skipped_periods"] == 100
    assert s["skipped_periods"] <= 30  # a loaded 2-core box may lose periods, not the run
    kinds = [t.to_state for t in res.transitions]
    assert State.FALLBACK in kinds and State.SAFE not in kinds[:-1]
    i = kinds.index(State.FALLBACK)
    assert kinds[i - 1] is State.DEGRADED
    assert "overran its deadline" in res.transitions[i - 1].cause
    assert "busy" in res.transitions[i].cause or "overran" in res.transitions[i].cause


def test_arming_is_explicit(make_harness, check_commands):
    h = make_harness([Fault("nan", 101, 20, None)])
    armed = []

    def operator(runner, t_s):
        if t_s >= 1.5 and not armed:
            armed.append(t_s)
            runner.request_arm()

    h.runner.on_period = operator
    h.run(2.5)
    check_commands(h.recorder.commands_V, n_periods=250)
    st = h.states
    k_safe = st.index("SAFE")
    assert set(st[k_safe:150]) == {"SAFE"}, "re-armed before the operator did"
    assert st[152] == "RUNNING" and st[-1] == "RUNNING"
    assert ("SAFE", "RUNNING", "operator armed") in h.transitions()


def test_registry_pid_as_fallback_holds_the_force(make_harness, check_commands, make_pi):
    registry = pytest.importorskip("flexmpc.control.registry")
    if "pid" not in registry.CONTROLLER_NAMES:
        pytest.skip("no pid in the registry")
    pid = registry.make_controller(
        "pid", input_limits_V=np.array([[0.0, 7.0], [-3.0, 4.0]]), control_period_s=0.01
    )
    h = make_harness([Fault("raise", 100, 10_000)], primary=make_pi(), fallback=pid)
    h.run(4.0)
    check_commands(h.recorder.commands_V, n_periods=400)
    assert [t[1] for t in h.transitions()[1:3]] == ["DEGRADED", "FALLBACK"]
    assert h.states[-1] == "FALLBACK"
    assert np.all(np.abs(h.run_y_N[-100:].mean(axis=0) - 12.0) < 0.5)


def test_a_controller_that_cannot_reset_is_never_armed(make_harness, check_commands):
    class Broken:
        preview_steps = 1

        def reset(self, y_past, u_past):
            raise ValueError("cannot start")

        def step(self, y, r):  # pragma: no cover - never called
            raise AssertionError("stepped without a reset")

    h = make_harness(primary=Broken())
    h.run(1.0)
    check_commands(h.recorder.commands_V)
    assert set(h.states) == {"SAFE"}
    assert h.transitions()[0] == (
        "SAFE", "SAFE", "not armed at start: controller reset failed: ValueError: cannot start"
    )


# ------------------------------------------- issue 22, D16: summaries skip rejected readings
@pytest.mark.parametrize("kind, magnitude", [("out_of_range", 1e308), ("nan", 0.0),
                                             ("inf", 0.0)])
def test_summaries_skip_the_readings_the_supervisor_rejected_and_count_them(make_harness, make_pi,
                                                                            kind, magnitude):
    h = make_harness([Fault(kind, 251, 2, 0, magnitude=magnitude)], primary=make_pi())
    s = h.run(3.0).summary
    assert ("RUNNING", "DEGRADED", "measurement: inner " +
            ("out of range" if kind == "out_of_range" else "not finite")) in h.transitions()
    for key in ("rmse_N", "mean_force_N", "rmse_settled_N", "max_abs_error_N",
                "peak_to_peak_force_N", "rmse_engaged_N"):
        assert s[key] is not None and all(v is not None and np.isfinite(v) for v in s[key]), \
            (key, s[key])
    assert s["rejected_samples"] == 2
    assert max(s["max_abs_error_N"]) < 20.0  # the rejected 1e308 is not in any figure
