"""The real-time loop: absolute deadlines, one supervised command per period, clean stop.

Each period ``k`` (deadline ``t0 + k T``): wait for the deadline; read ``y(k)``; the supervisor
checks it and chooses ``u(k)``; write ``u(k)``; queue a log row.  A loop that wakes more than a
period late skips the periods it lost (it never sends a burst to catch up) and counts them as
missed.  On a stop request (SIGINT/SIGTERM, :meth:`Runner.request_stop`) or at the end of the run
the supervisor lifts off (with engagement settings: the set point down, then) and ramps to the
retract command, which is written last; the run ends ``DISARMED``.  A lost link disarms the
supervisor (``SAFE``); the runner reconnects with a bounded exponential back-off, within the run's
duration, and stays disarmed until :meth:`Runner.request_arm` (SIGUSR1 from the command line).
The summary is built on every exit path, and its figures come from
:func:`~flexmpc.runtime.run_metrics.run_metrics`.
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import threading
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from flexmpc.errors import InputError
from flexmpc.runtime.loop_delay import measured_delay
from flexmpc.runtime.machine import Machine, MachineConnectionError, machine_extras
from flexmpc.runtime.phase_lock import PhaseLock
from flexmpc.runtime.realtime import gc_out_of_the_period
from flexmpc.runtime.run_metrics import run_metrics
from flexmpc.runtime.runlog import RunLogWriter
from flexmpc.runtime.supervisor import PeriodDecision, State, Supervisor, Transition
from flexmpc.runtime.timing import GrowingBuffer, LoopStats, SimulatedClock, WallClock
from flexmpc.sim.references import Reference

__all__ = ["Backoff", "RunResult", "Runner", "RunAborted", "stop_on_signals"]

_log = logging.getLogger("flexmpc.runtime")

#: Periods between two young-generation garbage collections (run after a write, in the slack).
_COLLECT_EVERY = 50
#: The parts of one period, in order: wake-up after the deadline, the read, the supervisor and
#: controller, the write.
_BUDGET_KEYS = ("wake_ms", "read_ms", "supervisor_and_controller_ms", "write_ms")
_TRACE_KEYS = ("t", "y0", "y1", "r0", "r1", "engaged", "speed", "tension", "rejected", "s0",
               "s1")


def _percentiles(v: np.ndarray) -> dict | None:
    """``{p50, p99, max}`` of ``v`` (None when empty)."""
    if not v.size:
        return None
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max())}


class RunAborted(RuntimeError):
    """The run could not go on (the machine stayed unreachable)."""


@dataclass(frozen=True)
class Backoff:
    """Bounded exponential back-off between reconnect attempts.

    Attributes
    ----------
    initial_s : float
        First wait, s.
    max_s : float
        Longest wait, s.
    max_attempts : int
        Attempts before the run is aborted.
    """

    initial_s: float = 0.1
    max_s: float = 2.0
    max_attempts: int = 30

    def __post_init__(self) -> None:
        if not (0 < self.initial_s <= self.max_s and math.isfinite(self.max_s)):
            raise InputError(
                f"back-off needs 0 < initial_s <= max_s, got {self.initial_s!r}, {self.max_s!r}"
            )
        if self.max_attempts < 1:
            raise InputError(f"max_attempts must be >= 1, got {self.max_attempts!r}")

    def delays_s(self) -> Iterator[float]:
        """The waits, s: ``initial_s``, doubling, capped at ``max_s``; ``max_attempts`` of them."""
        d = self.initial_s
        for _ in range(self.max_attempts):
            yield d
            d = min(2.0 * d, self.max_s)


@dataclass(frozen=True)
class RunResult:
    """What a run did.

    Attributes
    ----------
    summary : dict
        ``duration_s``, the figures of :func:`~flexmpc.runtime.run_metrics.run_metrics`
        (``rmse_N`` of the whole run, ``rmse_engaged_N`` after engagement, ...), ``period_ms``
        {p50, p99, max}, ``missed_deadline_share`` and more loop figures, ``final_state``,
        ``stop_cause``, ``aborted``, ``transitions``, ``fault_counts``, ``status_counts``,
        ``engagement`` (arming, contact, hand-over and engaged times, touchdown overshoot),
        ``warnings``.
    transitions : tuple of Transition
    time_s, y_N, u_V, reference_N : ndarray or None
        The trace (``None`` when the runner did not keep it), shapes (n,), (n, 2), (n, 2), (n, 2).
    states : tuple of str or None
        Supervisor state of each period.
    """

    summary: dict
    transitions: tuple[Transition, ...]
    time_s: np.ndarray | None = None
    y_N: np.ndarray | None = None
    u_V: np.ndarray | None = None
    reference_N: np.ndarray | None = None
    states: tuple[str, ...] | None = None


class Runner:
    """Run a supervised controller against a machine on absolute deadlines.

    Parameters
    ----------
    machine : Machine
    supervisor : Supervisor
    reference : Reference
    clock : WallClock or SimulatedClock, optional
        Default: the wall clock.
    log : RunLogWriter, optional
        Receives one row per period.
    keep_trace : bool
        Keep the trace in memory for :class:`RunResult` (off for long soaks).
    backoff : Backoff, optional
    on_period : callable, optional
        Called after each period as ``on_period(runner, t_s)`` (e.g. an operator model that arms).
    settle_s : float
        ``rmse_settled_N`` in the summary counts the periods from this run time on, s.
    arm_at_start : bool
        Arm in the first period (default) or start ``DISARMED`` and wait for
        :meth:`request_arm`.
    design_delay_periods : int, optional
        The loop delay the controllers were designed for (the model's ``loop_delay_periods``),
        periods; a loop whose delay, measured over its first periods, differs is stopped at
        once (SAFE; the summary's ``loop_delay_periods["mismatch"]``).  ``None``: the delay the
        loop shows at its start is the design delay.
    telemetry : object, optional
        Called once per recorded period, after its command went out, as
        ``telemetry.period(runner, k, t_s, y, decision, r, wake, prev_wake, deadline, done,
        missed)`` (``decision``: the period's :class:`~flexmpc.runtime.decision.PeriodDecision`);
        it must not block (the HMI's :class:`~flexmpc.hmi.link.HmiLink`: a
        shared-memory record, at most one operator action).
    """

    def __init__(
        self,
        machine: Machine,
        supervisor: Supervisor,
        reference: Reference,
        *,
        clock: WallClock | SimulatedClock | None = None,
        log: RunLogWriter | None = None,
        keep_trace: bool = True,
        backoff: Backoff | None = None,
        on_period=None,
        settle_s: float = 2.0,
        arm_at_start: bool = True,
        telemetry=None,
        design_delay_periods: int | None = None,
    ) -> None:
        self.design_delay_periods = design_delay_periods
        self.on_period = on_period
        self.telemetry = telemetry
        self.arm_at_start = bool(arm_at_start)
        self._u_trace: list[np.ndarray] = []
        self._n_rows = 0
        self._collect = None
        self.settle_s = float(settle_s)
        self.machine = machine
        self.supervisor = supervisor
        self.reference = reference
        self.clock = clock or WallClock()
        self.log = log
        self.keep_trace = keep_trace
        self.backoff = backoff or Backoff()
        self.period_s = float("nan")  # the machine's, once connected
        self._stop = threading.Event()
        self._stop_cause = ""
        self._arm = threading.Event()
        self.reconnects = 0

    # ----------------------------------------------------------------------- requests (any thread)
    def request_stop(self, cause: str = "stop requested") -> None:
        """Ask the loop to stop: it lifts off, writes the retract command last and returns."""
        if not self._stop.is_set():
            self._stop_cause = cause
            self._stop.set()

    @property
    def stopping(self) -> bool:
        """Whether a stop was requested (the loop is ending or lifting off)."""
        return self._stop.is_set()

    def request_arm(self) -> None:
        """Ask the loop to arm (hand control to the primary controller) at the next period."""
        self._arm.set()

    # ---------------------------------------------------------------------------------- run
    def run(self, duration_s: float | None = None) -> RunResult:
        """Run for ``duration_s`` (or until a stop request), reconnects included.

        Whatever happens (the machine lost for good, an exception), the summary is built; a run
        that could not go on has ``aborted`` true and its cause in ``stop_cause`` (a
        :class:`RunAborted` from :meth:`run` only where the first connect failed).  A loop whose
        delay, measured over its first periods, is not the one the controllers were designed
        for stops at once, SAFE, with ``loop_delay_periods["mismatch"]`` saying so.

        Parameters
        ----------
        duration_s : float, optional
            Run time, s, from the first period to the start of the lift-off; ``None``: until
            :meth:`request_stop`.

        Returns
        -------
        RunResult
        """
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
            raise InputError(f"duration_s must be a positive number of seconds, got {duration_s!r}")
        u0 = self.machine.connect()
        T = self.period_s = float(self.machine.control_period_s)
        n = None if duration_s is None else int(round(duration_s / T))
        sup = self.supervisor
        clock = self.clock
        self._stats = stats = LoopStats(T, capacity=(n or 60_000) + 16)
        self._trace = {key: GrowingBuffer((n or 60_000) + 16) for key in _TRACE_KEYS}
        self._budget = {key: GrowingBuffer((n or 60_000) + 16) for key in _BUDGET_KEYS}
        self._states: list[str] = []
        self._engaged_delays: Counter = Counter()
        self._phase_locked = (bool(getattr(self.machine, "phase_locked", False))
                              and not getattr(clock, "simulated", False))
        self._phase_lock = PhaseLock(T)
        stack = contextlib.ExitStack()
        self._collect = None
        if not getattr(clock, "simulated", False):  # the collector runs in the slack only
            self._collect = stack.enter_context(gc_out_of_the_period())
        sup.loop_delay.expect(self.design_delay_periods)
        y0, self._last_seq = self.machine.read()
        sup.start(y0, u0, armed=self.arm_at_start)
        self._preview = sup.preview_steps
        self._stale = 0
        k = 0
        self._t0 = clock.now()
        self._acquire_phase()
        t0 = self._t0
        self._t_end = None if duration_s is None else t0 + duration_s
        self._prev_wake = None
        self._aborted = ""
        self._liftoff_from = 0
        try:
            while not self._stop.is_set() and (n is None or k < n):
                deadline = self._t0 + k * T
                clock.sleep_until(deadline)
                wake = clock.now()
                if wake > deadline + T:
                    lost = int((wake - deadline) // T)
                    if n is not None:
                        lost = min(lost, n - k)  # periods past the end are not lost, just over
                    k += lost
                    stats.skipped += lost
                    deadline = self._t0 + k * T
                    if n is not None and k >= n:
                        break
                t_run = k * T
                if self._arm.is_set():
                    self._arm.clear()
                    sup.arm(t_run, "operator armed")
                try:
                    self._period(k, t_run, wake, deadline)
                except MachineConnectionError as exc:
                    # the period whose read or write failed is logged and counted (missed), with
                    # the transition to SAFE, before the reconnect attempts
                    sup.disarm(t_run, f"connection lost: {exc}")
                    nan2 = np.full(2, np.nan)
                    rr = self.reference.preview(t_run - T, self._preview + 1, T)
                    self._record(k, t_run, nan2, sup.decision_without_step(), rr[0], wake,
                                 deadline, {}, missed=True)
                    k += 1
                    k, self._t0, self._last_seq = self._reconnect(k, t_run, exc, stats)
                    self._stale = 0
                    if self._aborted:
                        break
                    continue
                k += 1
                if self.on_period is not None:
                    self.on_period(self, t_run)
        except KeyboardInterrupt:
            self._stop_cause = self._stop_cause or "KeyboardInterrupt"
        except BaseException as exc:
            self._aborted = f"{type(exc).__name__}: {exc}"
            _log.exception("run aborted")
        stop_cause = self._aborted or self._stop_cause or "run finished"
        try:
            if not self._aborted:
                self._lift_off(stop_cause, k)
            else:
                self._liftoff_from = stats.n_periods
                sup.disarm(k * T, stop_cause)
        finally:
            sup.close()
            stack.close()
        return self._result(stop_cause)

    def _period(self, k: int, t_run: float, wake: float, deadline: float, *,
                budget: bool = True) -> None:
        """One period, the same in the hold and the lift-off: read ``y(k)`` with the machine's
        counters, measure the loop delay, let the supervisor choose ``u(k)``, write it, keep
        the period on the machine's phase, record it."""
        T = self.period_s
        clock, sup = self.clock, self.supervisor
        rr = self.reference.preview(t_run - T, self._preview + 1, T)
        y, seq = self.machine.read()
        t_read = clock.now()
        extras = machine_extras(self.machine)
        self._stale = self._stale + 1 if seq == self._last_seq else 0
        self._last_seq = seq
        delay = measured_delay(extras)
        decision = sup.step(t_run, y, rr[1:], stale_periods=self._stale,
                            machine_fault=extras.get("fault", ""), loop_delay_periods=delay)
        t_step = clock.now()
        self.machine.write(decision.command_V)
        if budget:  # the latency budget covers the periods before the lift-off
            self._budget_add(wake - deadline, t_read - wake, t_step - t_read,
                             clock.now() - t_step)
        self._follow_phase()
        self._record(k, t_run, y, decision, rr[0], wake, deadline, extras, delay=delay)
        if sup.loop_delay.mismatch and not self._stop.is_set():
            self.request_stop(sup.loop_delay.mismatch)

    def _acquire_phase(self) -> None:
        """On a phase-locked machine, before period 0: wait for one of the machine's ticks and
        put period 0 just after the next, so the loop runs on the machine's phase from its
        first period (:class:`~flexmpc.runtime.phase_lock.PhaseLock` then finds the tick's
        boundary within a second and tracks it)."""
        if not self._phase_locked:
            return
        for _ in range(3):
            t = self.clock.now()
            _, self._last_seq = self.machine.read()
            phase = getattr(self.machine, "read_phase_s", None)
            if phase is not None:
                self._t0 = t + self._phase_lock.start_offset_s(float(phase))
                return

    def _follow_phase(self) -> None:
        """Keep the periods on the machine's tick (:class:`~flexmpc.runtime.phase_lock.PhaseLock`
        turns the read's polls and wait into the move of the next wake-up): the command then
        reaches the machine well before its next tick, and the loop delay stays fixed."""
        if not self._phase_locked:
            return
        self._t0 += self._phase_lock.step(int(getattr(self.machine, "read_polls", 1)),
                                          getattr(self.machine, "read_phase_s", None))

    # ------------------------------------------------------------------------------ helpers
    def _record(self, k, t_run, y, decision: PeriodDecision, r_now, wake, deadline, extras,
                missed=None, delay=None) -> None:
        """Count and log one period (every logged row is a counted period): the trace, the run
        log and the telemetry all read the period's decision."""
        done = self.clock.now()
        if missed is None:
            missed = done > deadline + self.period_s
        self._stats.record(wake, deadline, done, missed=missed)
        y = np.asarray(y, dtype=float).reshape(-1)[:2]
        self._last_y = y
        sp, u, engaged = decision.setpoint_N, decision.command_V, decision.engaged
        tr = self._trace
        state = decision.state.value
        speed = float(extras.get("web_speed_mm_per_s", math.nan))
        tension = float(extras.get("web_tension_N", math.nan))
        if engaged:
            self._engaged_delays["unknown" if delay is None else int(delay)] += 1
        # a reading the supervisor refused (NaN, 1e308, a spike ...) is left out of the figures
        rejected = decision.rejected
        for key, v in (("t", t_run), ("y0", y[0]), ("y1", y[1]), ("r0", r_now[0]),
                       ("r1", r_now[1]), ("engaged", float(engaged)), ("speed", speed),
                       ("tension", tension), ("rejected", float(rejected)), ("s0", sp[0]),
                       ("s1", sp[1])):
            tr[key].append(v)
        self._states.append(state)
        if self.keep_trace:
            self._u_trace.append(np.asarray(u, dtype=float).copy())
        if self.log is not None:
            self._log_row(t_run, y, decision, r_now, wake, deadline, done, missed, speed,
                          tension, delay)
        if self.telemetry is not None:
            self.telemetry.period(self, k, t_run, y, decision, r_now, wake, self._prev_wake,
                                  deadline, done, missed)
        self._prev_wake = wake
        if self._collect is not None and k % _COLLECT_EVERY == 0:
            self._collect()  # after the write, in the period's slack

    def _budget_add(self, *parts_s: float) -> None:
        for key, v in zip(_BUDGET_KEYS, parts_s, strict=True):
            self._budget[key].append(v * 1e3)

    def _latency_budget(self) -> dict:
        """p50, p99 and max of each part of a period, ms (the run's periods before the lift-off);
        with a machine that pipelines its writes, also the server's answer to each command
        (``write_answer_ms``, after the period's write returned) and ``late_answers`` (answers
        more than one period after the command was sent)."""
        out = {}
        for key, buf in self._budget.items():
            out[key] = _percentiles(buf.values())
        acks = getattr(self.machine, "ack_latencies_s", None)
        if acks:
            out["write_answer_ms"] = _percentiles(1e3 * np.fromiter(acks, dtype=float))
            out["late_answers"] = int(getattr(self.machine, "late_acks", 0))
        return out

    def _result(self, stop_cause: str) -> RunResult:
        sup = self.supervisor
        stats = self._stats
        T = self.period_s
        tr = {key: buf.values() for key, buf in self._trace.items()}
        y = np.column_stack([tr["y0"], tr["y1"]]) if tr["t"].size else np.zeros((0, 2))
        r = np.column_stack([tr["r0"], tr["r1"]]) if tr["t"].size else np.zeros((0, 2))
        m = self._liftoff_from  # the figures cover the run up to the lift-off
        speed, tension = tr["speed"][:m], tr["tension"][:m]
        metrics = run_metrics(
            tr["t"][:m], y[:m], r[:m], engaged=tr["engaged"][:m] > 0.5, settle_s=self.settle_s,
            rejected=tr["rejected"][:m] > 0.5,
            period_s=T, web_speed_mm_per_s=speed if np.any(np.isfinite(speed)) else None,
            web_tension_N=tension if np.any(np.isfinite(tension)) else None,
            setpoint_N=np.column_stack([tr["s0"], tr["s1"]])[:m] if tr["t"].size else None,
        )
        loop = stats.summary()
        eng = sup.engagement_record.to_dict() if sup.engagement_record is not None else {}
        summary = {
            "duration_s": float(stats.n_periods * T),
            **metrics,
            "period_ms": loop["period_ms"],
            "missed_deadline_share": loop["missed_deadline_share"],
            "lateness_ms": loop["lateness_ms"],
            "compute_ms": loop["compute_ms"],
            "periods": loop["periods"],
            "missed_deadlines": loop["missed_deadlines"],
            "skipped_periods": loop["skipped_periods"],
            "disconnected_periods": loop["disconnected_periods"],
            "liftoff_periods": stats.n_periods - self._liftoff_from,
            "latency_budget_ms": self._latency_budget(),
            "reconnects": self.reconnects,
            "final_state": sup.state.value,
            "stop_cause": stop_cause,
            "aborted": bool(self._aborted),
            "fault_counts": dict(sup.fault_counts),
            "status_counts": dict(sup.status_counts),
            "engagement": eng,
            "loop_delay_periods": self._delay_summary(),
            "tracks_reference": sup.tracks,
            "warnings": list(sup.warnings),
            "transitions": [
                {"time_s": tr_.time_s, "from": tr_.from_state.value, "to": tr_.to_state.value,
                 "cause": tr_.cause}
                for tr_ in sup.transitions
            ],
        }
        if self.log is not None:
            summary["log_rows"] = self._n_rows
            summary["log_dropped_rows"] = self.log.dropped_rows
        if self.keep_trace and tr["t"].size:
            return RunResult(
                summary, tuple(sup.transitions), tr["t"], y, np.array(self._u_trace), r,
                tuple(self._states),
            )
        return RunResult(summary, tuple(sup.transitions))

    def _delay_summary(self) -> dict:
        """The run's loop delay: the design value and where it came from, the histogram of
        every period (probe included) and of the engaged periods, and their shares at the
        design delay."""
        out = dict(self.supervisor.loop_delay.summary())
        design = out["design_periods"]
        eng = self._engaged_delays
        total = sum(eng.values())
        ints = sorted(k for k in eng if k != "unknown")
        out["engaged_histogram"] = {str(k): eng[k] for k in ints} | (
            {"unknown": eng["unknown"]} if "unknown" in eng else {})
        out["engaged_share_at_design"] = (eng.get(design, 0) / total
                                          if total and design is not None else None)
        return out

    def _log_row(self, t_run, y, d: PeriodDecision, r, wake, deadline, done, missed, speed,
                 tension, delay) -> None:
        u, sp, info = d.command_V, d.setpoint_N, d.info
        bias = info.output_bias if info is not None else (math.nan, math.nan)
        status = str(info.status) if info is not None else ""
        prev_wake = self._prev_wake
        self._n_rows += 1
        self.log.append((
            float(t_run), float(u[0]), float(u[1]), float(y[0]), float(y[1]),
            float(r[0]), float(r[1]), float(sp[0]), float(sp[1]), d.state.value,
            d.source, d.fault, status,
            "; ".join(f"{tr.from_state}->{tr.to_state}: {tr.cause}" for tr in d.transitions),
            (wake - prev_wake) * 1e3 if prev_wake is not None else math.nan,
            (wake - deadline) * 1e3, (done - wake) * 1e3, d.solve_time_s * 1e6,
            float(bias[0]), float(bias[1]), speed, tension, bool(missed),
            -1 if delay is None else int(delay),
        ))

    def _wait(self, dt_s: float) -> None:
        if isinstance(self.clock, SimulatedClock):
            self.clock.advance(dt_s)
        else:
            self._stop.wait(dt_s)

    def _remaining_s(self) -> float:
        return math.inf if self._t_end is None else self._t_end - self.clock.now()

    def _reconnect(self, k: int, t_run: float, exc: Exception, stats: LoopStats):
        """Reconnect with back-off, within the run's time; sets ``_aborted`` when it gives up."""
        sup = self.supervisor
        sup.disarm(t_run, f"connection lost: {exc}")
        sup.loop_delay.clear_window()
        stats.break_sequence()
        self._prev_wake = None
        began = self.clock.now()
        u_applied = None
        attempts = 0
        for delay in self.backoff.delays_s():
            if self._stop.is_set():
                break
            if self._remaining_s() <= delay:
                self._aborted = f"connection lost ({exc}); not back within the run's duration"
                break
            self._wait(delay)
            attempts += 1
            try:
                within = getattr(self.machine, "reconnect_within", None)
                remaining = self._remaining_s()
                if within is not None and math.isfinite(remaining):
                    u_applied = within(max(remaining, 0.05))
                else:
                    u_applied = self.machine.reconnect()
            except MachineConnectionError as again:
                _log.warning("reconnect attempt %d failed: %s", attempts, again)
                continue
            break
        else:
            self._aborted = (
                f"machine unreachable after {self.backoff.max_attempts} reconnect attempts ({exc})"
            )
        lost = int(math.ceil((self.clock.now() - began) / self.period_s))
        stats.disconnected_periods += lost
        k += lost
        if self._aborted:
            sup.note(k * self.period_s, self._aborted)
            return k, self.clock.now() - k * self.period_s, -1
        if u_applied is None:  # a stop request came while reconnecting
            return k, self.clock.now() - k * self.period_s, -1
        self.reconnects += 1
        self._phase_lock.reset()  # the machine's tick is found again
        sup.resync(u_applied)
        sup.note(k * self.period_s, "reconnected; disarmed until armed")
        t0 = self.clock.now() - k * self.period_s
        try:
            _, seq = self.machine.read()
        except MachineConnectionError:
            seq = -1
        return k, t0, seq

    def _lift_off(self, cause: str, k: int) -> None:
        """Commanded stop: lift off (set point down, then the retract ramp), paced; the retract
        command is written last.  Every period is the same period body as the hold's, counted
        and logged like the others."""
        sup = self.supervisor
        T = self.period_s
        sup.lift_off(k * T, cause)
        self._liftoff_from = self._stats.n_periods
        eng = sup.engagement
        sp = sup.last_setpoint_N
        span_N = float(np.nanmax(np.abs(sp))) if np.any(np.isfinite(sp)) else 0.0
        ramp_N = span_N / eng.setpoint_rate_N_per_s / T if eng is not None else 0.0
        wait = (eng.liftoff_wait_s / T) if eng is not None else 0.0
        span_V = float(np.max(np.abs(sup.limits_V[:, 1] - sup.limits_V[:, 0])))
        max_periods = int(math.ceil(ramp_N + wait + span_V / max(sup.retract_step_V[0], 1e-12)))
        max_periods += 200
        try:
            for _ in range(max_periods):
                if sup.state in (State.SAFE, State.DISARMED) and sup.at_retract:
                    break
                deadline = self._t0 + k * T
                self.clock.sleep_until(deadline)
                wake = self.clock.now()
                self._period(k, k * T, wake, deadline, budget=False)
                k += 1
            if not (sup.state in (State.SAFE, State.DISARMED) and sup.at_retract):
                sup.disarm(k * T, "lift-off did not finish; retracting", fault=True)
            self.clock.sleep_until(self._t0 + k * T)
            self.machine.write(sup.retract_V.copy())
        except MachineConnectionError as exc:
            _log.error("could not write the retract command: %s", exc)
            sup.disarm(k * T, f"connection lost during lift-off: {exc}")


@contextlib.contextmanager
def stop_on_signals(runner: Runner) -> Iterator[None]:
    """While inside, SIGINT and SIGTERM ask ``runner`` to stop and SIGUSR1 asks it to arm.

    The previous handlers are restored on exit.  Only from the main thread.
    """

    def on_stop(signum, frame):  # noqa: ARG001
        runner.request_stop(f"signal {signal.Signals(signum).name}")

    def on_arm(signum, frame):  # noqa: ARG001
        runner.request_arm()

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, on_stop)
    signal.signal(signal.SIGTERM, on_stop)
    has_usr1 = hasattr(signal, "SIGUSR1")
    if has_usr1:
        old[signal.SIGUSR1] = signal.getsignal(signal.SIGUSR1)
        signal.signal(signal.SIGUSR1, on_arm)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


