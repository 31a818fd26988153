"""The real-time loop: absolute deadlines, one supervised command per period, clean stop.

Each period ``k`` (deadline ``t0 + k T``): wait for the deadline; read ``y(k)``; the supervisor
checks it and chooses ``u(k)``; write ``u(k)``; queue a log row.  A loop that wakes more than a
period late skips the periods it lost (it never sends a burst to catch up) and counts them as
missed.  On a stop request (SIGINT/SIGTERM, :meth:`Runner.request_stop`) or at the end of the run
the supervisor ramps to the retract command, which is written last.  A lost link disarms the
supervisor; the runner reconnects with a bounded exponential back-off and stays disarmed until
:meth:`Runner.request_arm` (SIGUSR1 from the command line).
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from flexmpc.errors import InputError
from flexmpc.runtime.machine import Machine, MachineConnectionError
from flexmpc.runtime.runlog import RunLogWriter
from flexmpc.runtime.supervisor import Supervisor, Transition
from flexmpc.runtime.timing import LoopStats, SimulatedClock, WallClock
from flexmpc.sim.references import Reference

__all__ = ["Backoff", "RunResult", "Runner", "RunAborted", "stop_on_signals"]

_log = logging.getLogger("flexmpc.runtime")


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


class _RunningMetrics:
    """Mean, peak-to-peak and RMSE of the force per end, without keeping the trace; also the
    RMSE after ``settle_s``."""

    def __init__(self, settle_s: float = 0.0) -> None:
        self.settle_s = float(settle_s)
        self.n_settled = 0
        self.e2_settled = np.zeros(2)
        self.n = np.zeros(2)
        self.s = np.zeros(2)
        self.e2 = np.zeros(2)
        self.lo = np.full(2, np.inf)
        self.hi = np.full(2, -np.inf)

    def add(self, y: np.ndarray, r: np.ndarray, t_s: float) -> None:
        ok = np.isfinite(y)
        if ok.all():
            e2 = (r - y) ** 2
            self.n += 1
            self.s += y
            self.e2 += e2
            if t_s >= self.settle_s:
                self.n_settled += 1
                self.e2_settled += e2
            np.minimum(self.lo, y, out=self.lo)
            np.maximum(self.hi, y, out=self.hi)

    def summary(self) -> dict:
        n = np.maximum(self.n, 1)
        have = self.n > 0
        mean = np.where(have, self.s / n, np.nan)
        ptp = np.where(have, self.hi - self.lo, np.nan)
        rmse = np.where(have, np.sqrt(self.e2 / n), np.nan)
        def clean(a):
            return [float(v) if math.isfinite(v) else None for v in a]
        settled = (
            np.sqrt(self.e2_settled / self.n_settled) if self.n_settled else np.full(2, np.nan)
        )
        return {"mean_force_N": clean(mean), "peak_to_peak_force_N": clean(ptp), "rmse_N": clean(rmse),
                "settle_s": self.settle_s, "rmse_settled_N": clean(settled)}


@dataclass(frozen=True)
class RunResult:
    """What a run did.

    Attributes
    ----------
    summary : dict
        ``duration_s``, ``mean_force_N``, ``peak_to_peak_force_N``, ``rmse_N`` (as
        ``flexmpc simulate``), ``period_ms`` {p50, p99, max}, ``missed_deadline_share`` and more
        loop figures, ``final_state``, ``transitions``, ``fault_counts``, ``stop_cause``.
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
    telemetry : object, optional
        Called once per period, after the command went out, as ``telemetry.period(runner, k,
        t_s, y, u, r, wake, prev_wake, deadline, done, missed)``; it must not block (the HMI's
        :class:`~flexmpc.hmi.link.HmiLink`: a shared-memory record, one operator action).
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
        telemetry=None,
    ) -> None:
        self.on_period = on_period
        self.telemetry = telemetry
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
        """Ask the loop to stop: it ramps to the retract command, writes it last and returns."""
        if not self._stop.is_set():
            self._stop_cause = cause
            self._stop.set()

    def request_arm(self) -> None:
        """Ask the loop to arm (hand control to the primary controller) at the next period."""
        self._arm.set()

    # ---------------------------------------------------------------------------------- run
    def run(self, duration_s: float | None = None) -> RunResult:
        """Run for ``duration_s`` (or until a stop request).

        Parameters
        ----------
        duration_s : float, optional
            Run time, s; ``None``: until :meth:`request_stop`.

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
        stats = LoopStats(T, capacity=(n or 60_000) + 16)
        metrics = _RunningMetrics(self.settle_s)
        trace: dict[str, list] = {"t": [], "y": [], "u": [], "r": [], "s": []}
        y0, last_seq = self.machine.read()
        sup.start(y0, u0)
        preview = sup.preview_steps
        stale = 0
        k = 0
        t0 = clock.now()
        prev_wake = None
        self._n_logged = 0
        try:
            while not self._stop.is_set() and (n is None or k < n):
                deadline = t0 + k * T
                clock.sleep_until(deadline)
                wake = clock.now()
                if wake > deadline + T:
                    lost = int((wake - deadline) // T)
                    k += lost
                    stats.skipped += lost
                    deadline = t0 + k * T
                    if n is not None and k >= n:
                        break
                t_run = k * T
                if self._arm.is_set():
                    self._arm.clear()
                    sup.arm(t_run, "operator armed")
                try:
                    y, seq = self.machine.read()
                    stale = stale + 1 if seq == last_seq else 0
                    last_seq = seq
                    rr = self.reference.preview(t_run - T, preview + 1, T)
                    u = sup.step(t_run, y, rr[1:], stale_periods=stale)
                    self.machine.write(u)
                except MachineConnectionError as exc:
                    k, t0, last_seq = self._reconnect(k, t_run, exc, stats)
                    stale = 0
                    continue
                done = clock.now()
                missed = done > deadline + T
                stats.record(wake, deadline, done, missed=missed)
                r_now = rr[0]
                metrics.add(y, r_now, t_run)
                if self.keep_trace:
                    trace["t"].append(t_run)
                    trace["y"].append(np.asarray(y, dtype=float).reshape(-1)[:2].copy())
                    trace["u"].append(u)
                    trace["r"].append(r_now)
                    trace["s"].append(sup.state.value)
                if self.log is not None:
                    self._log_row(t_run, y, u, r_now, wake, prev_wake, deadline, done, missed)
                if self.telemetry is not None:
                    self.telemetry.period(
                        self, k, t_run, y, u, r_now, wake, prev_wake, deadline, done, missed
                    )
                prev_wake = wake
                k += 1
                if self.on_period is not None:
                    self.on_period(self, t_run)
        except KeyboardInterrupt:
            self._stop_cause = self._stop_cause or "KeyboardInterrupt"
        except BaseException:
            sup.close()
            raise
        stop_cause = self._stop_cause or "run finished"
        try:
            self._retract(stop_cause, k, t0, stats)
        finally:
            sup.close()
        loop = stats.summary()
        summary = {
            "duration_s": float(stats.n_periods * T),
            **metrics.summary(),
            "period_ms": loop["period_ms"],
            "missed_deadline_share": loop["missed_deadline_share"],
            "lateness_ms": loop["lateness_ms"],
            "compute_ms": loop["compute_ms"],
            "periods": loop["periods"],
            "missed_deadlines": loop["missed_deadlines"],
            "skipped_periods": loop["skipped_periods"],
            "disconnected_periods": loop["disconnected_periods"],
            "reconnects": self.reconnects,
            "final_state": sup.state.value,
            "stop_cause": stop_cause,
            "fault_counts": dict(sup.fault_counts),
            "transitions": [
                {"time_s": tr.time_s, "from": tr.from_state.value, "to": tr.to_state.value,
                 "cause": tr.cause}
                for tr in sup.transitions
            ],
        }
        if self.log is not None:
            summary["log_dropped_rows"] = self.log.dropped_rows
        if self.keep_trace and trace["t"]:
            return RunResult(
                summary, tuple(sup.transitions), np.array(trace["t"]), np.array(trace["y"]),
                np.array(trace["u"]), np.array(trace["r"]), tuple(trace["s"]),
            )
        return RunResult(summary, tuple(sup.transitions))

    # ------------------------------------------------------------------------------ helpers
    def _log_row(self, t_run, y, u, r, wake, prev_wake, deadline, done, missed) -> None:
        sup = self.supervisor
        new = sup.transitions[self._n_logged :]
        self._n_logged = len(sup.transitions)
        info = sup.last_info
        bias = info.output_bias if info is not None else (math.nan, math.nan)
        y = np.asarray(y, dtype=float).reshape(-1)
        self.log.append((
            float(t_run), float(u[0]), float(u[1]), float(y[0]), float(y[1]),
            float(r[0]), float(r[1]), sup.state.value, sup.last_source, sup.last_fault,
            "; ".join(f"{tr.from_state}->{tr.to_state}: {tr.cause}" for tr in new),
            (wake - prev_wake) * 1e3 if prev_wake is not None else math.nan,
            (wake - deadline) * 1e3, (done - wake) * 1e3, sup.last_solve_time_s * 1e6,
            float(bias[0]), float(bias[1]), bool(missed),
        ))

    def _wait(self, dt_s: float) -> None:
        if isinstance(self.clock, SimulatedClock):
            self.clock.advance(dt_s)
        else:
            self._stop.wait(dt_s)

    def _reconnect(self, k: int, t_run: float, exc: Exception, stats: LoopStats):
        sup = self.supervisor
        sup.disarm(t_run, f"connection lost: {exc}")
        stats.break_sequence()
        began = self.clock.now()
        u_applied = None
        for attempt, delay in enumerate(self.backoff.delays_s(), start=1):
            if self._stop.is_set():
                break
            self._wait(delay)
            try:
                u_applied = self.machine.reconnect()
            except MachineConnectionError as again:
                _log.warning("reconnect attempt %d failed: %s", attempt, again)
                continue
            break
        else:
            raise RunAborted(
                f"machine unreachable after {self.backoff.max_attempts} reconnect attempts"
            ) from exc
        if u_applied is None:  # a stop request came while reconnecting
            return k, self.clock.now() - k * self.period_s, -1
        self.reconnects += 1
        sup.resync(u_applied)
        lost = int(math.ceil((self.clock.now() - began) / self.period_s))
        stats.disconnected_periods += lost
        k += lost
        sup.note(k * self.period_s, "reconnected; disarmed until armed")
        t0 = self.clock.now() - k * self.period_s
        try:
            _, seq = self.machine.read()
        except MachineConnectionError:
            seq = -1
        return k, t0, seq

    def _retract(self, cause: str, k: int, t0: float, stats: LoopStats) -> None:
        """Ramp to the retract command, paced, and write it last."""
        sup = self.supervisor
        T = self.period_s
        sup.disarm(k * T, cause)
        span = float(np.max(np.abs(sup.last_command_V - sup.retract_V)))
        max_periods = int(math.ceil(span / max(sup.retract_step_V[0], 1e-12))) + 2
        try:
            for _ in range(max_periods):
                if sup.at_retract:
                    break
                deadline = t0 + k * T
                self.clock.sleep_until(deadline)
                wake = self.clock.now()
                y, _ = self.machine.read()
                u = sup.step(k * T, y, self.reference.preview(k * T, sup.preview_steps, T))
                self.machine.write(u)
                if self.log is not None:
                    r_now = self.reference.values_N(np.array([k * T]))[0]
                    done = self.clock.now()
                    self._log_row(k * T, y, u, r_now, wake, None, deadline, done, False)
                k += 1
            self.clock.sleep_until(t0 + k * T)
            self.machine.write(sup.retract_V.copy())
        except MachineConnectionError as exc:
            _log.error("could not write the retract command: %s", exc)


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


