"""Clocks for the loop (wall clock on absolute deadlines, or simulated) and its period statistics."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["WallClock", "SimulatedClock", "GrowingBuffer", "LoopStats", "default_clock"]


class WallClock:
    """Monotonic wall clock; :meth:`sleep_until` waits for an absolute deadline.

    It sleeps until ``spin_s`` before the deadline, then spins, which keeps wake-up jitter in the
    tens of microseconds on an idle core without busy-waiting the whole period.

    Parameters
    ----------
    spin_s : float
        Busy-wait before each deadline, s.
    """

    simulated = False

    def __init__(self, spin_s: float = 0.0005) -> None:
        self.spin_s = float(spin_s)

    @staticmethod
    def now() -> float:
        """Seconds on :func:`time.perf_counter`."""
        return time.perf_counter()

    def sleep_until(self, deadline_s: float) -> None:
        """Return at (or just after) ``deadline_s``, never before."""
        while True:
            remaining = deadline_s - time.perf_counter()
            if remaining <= 0.0:
                return
            if remaining > self.spin_s:
                time.sleep(remaining - self.spin_s)


class SimulatedClock:
    """A clock that jumps to each deadline: simulated time, as fast as the computer goes.

    A test or a fault injector may :meth:`advance` it to model a slow step.
    """

    simulated = True

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)

    def now(self) -> float:
        """Simulated seconds."""
        return self._t

    def sleep_until(self, deadline_s: float) -> None:
        """Jump to ``deadline_s`` (if it is ahead)."""
        if deadline_s > self._t:
            self._t = float(deadline_s)

    def advance(self, dt_s: float) -> None:
        """Let ``dt_s`` seconds pass."""
        self._t += float(dt_s)


def default_clock(machine) -> WallClock | SimulatedClock:
    """The clock for a connected ``machine``: simulated time for a lock-step machine (each write
    steps it, so the loop need not wait), else the wall clock."""
    return SimulatedClock() if getattr(machine, "mode", "") == "lockstep" else WallClock()


class GrowingBuffer:
    """An append-only float buffer in chunks (no per-sample Python objects).

    Parameters
    ----------
    capacity : int
        First allocation, samples.
    """

    def __init__(self, capacity: int = 4096) -> None:
        self._a = np.empty(max(16, int(capacity)))
        self._n = 0

    def append(self, value: float) -> None:
        """Add one sample."""
        if self._n == self._a.size:
            self._a = np.concatenate([self._a, np.empty(self._a.size)])
        self._a[self._n] = value
        self._n += 1

    def __len__(self) -> int:
        return self._n

    def values(self) -> np.ndarray:
        """The samples so far (a view), shape (n,)."""
        return self._a[: self._n]


class LoopStats:
    """Period, wake-up lateness and compute time of a paced loop.

    Parameters
    ----------
    period_s : float
        Nominal period, s.
    capacity : int
        Expected number of periods (pre-allocation).
    """

    def __init__(self, period_s: float, capacity: int = 4096) -> None:
        self.period_s = float(period_s)
        self.periods_s = GrowingBuffer(capacity)
        self.lateness_s = GrowingBuffer(capacity)
        self.compute_s = GrowingBuffer(capacity)
        self.n_periods = 0
        self.missed = 0
        self.skipped = 0
        self.disconnected_periods = 0
        self._last_wake: float | None = None

    def record(self, wake_s: float, deadline_s: float, done_s: float, *, missed: bool) -> None:
        """Record one period: when the loop woke, its deadline, when its command was sent."""
        if self._last_wake is not None:
            self.periods_s.append(wake_s - self._last_wake)
        self._last_wake = wake_s
        self.lateness_s.append(wake_s - deadline_s)
        self.compute_s.append(done_s - wake_s)
        self.n_periods += 1
        self.missed += int(missed)

    def break_sequence(self) -> None:
        """Forget the last wake-up (after a pause, e.g. a reconnect)."""
        self._last_wake = None

    def summary(self) -> dict:
        """Statistics in ms and shares.

        Returns
        -------
        dict
            ``period_ms`` {p50, p99, max}, ``lateness_ms`` {p50, p99, max}, ``compute_ms``
            {p50, p99, max}, ``missed_deadline_share`` (missed and skipped periods over all),
            ``periods``, ``missed_deadlines``, ``skipped_periods``, ``disconnected_periods``.
        """

        def pct(buf: GrowingBuffer) -> dict:
            v = buf.values()
            if v.size == 0:
                return {"p50": None, "p99": None, "max": None}
            p50, p99 = np.percentile(v, [50, 99])
            return {"p50": float(p50 * 1e3), "p99": float(p99 * 1e3), "max": float(v.max() * 1e3)}

        total = self.n_periods + self.skipped
        return {
            "period_ms": pct(self.periods_s),
            "lateness_ms": pct(self.lateness_s),
            "compute_ms": pct(self.compute_s),
            "missed_deadline_share": (self.missed + self.skipped) / total if total else 0.0,
            "periods": self.n_periods,
            "missed_deadlines": self.missed,
            "skipped_periods": self.skipped,
            "disconnected_periods": self.disconnected_periods,
        }
