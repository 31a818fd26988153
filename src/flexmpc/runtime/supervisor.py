"""The safety supervisor between the controller and the machine.

Every period it checks the measurement, runs the primary controller (or the fallback), checks the
command and sends one command, always finite, within the limits and within the rate limit.  States:

* ``RUNNING``: the primary controller drives.
* ``DEGRADED``: a bad measurement or a failed controller step (exception, non-finite command,
  deadline overrun); the last good command is held.  Back to ``RUNNING`` after
  ``recover_periods`` good periods; after ``hold_periods`` bad periods in a row, a controller fault
  leads to ``FALLBACK`` (or ``SAFE`` without a fallback) and a measurement fault to ``SAFE``.
* ``FALLBACK``: the fallback controller (a PID) drives; it stays there until an operator arms;
  ``hold_periods`` bad periods in a row lead to ``SAFE``.
* ``SAFE``: a ramp at ``retract_rate_V_per_s`` to the retract command, which lifts the roller off
  the web.  Only :meth:`Supervisor.arm` leaves it: the supervisor never re-arms by itself.

Every transition is recorded (:attr:`Supervisor.transitions`) and logged with its cause.
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field

import numpy as np

from flexmpc.control.protocol import Controller, ControllerInfo
from flexmpc.errors import InputError
from flexmpc.runtime.checks import MeasurementLimits, check_measurement, limit_command

__all__ = [
    "State",
    "Transition",
    "SupervisorConfig",
    "Supervisor",
    "InlineCall",
    "ThreadedCall",
    "DEFAULT_RETRACT_V",
]

_log = logging.getLogger("flexmpc.runtime")

#: The twin's retract command (inner, outer), V: lifts the print roller off the web.
DEFAULT_RETRACT_V: tuple[float, float] = (0.0, -2.0)


class State(enum.StrEnum):
    """Supervisor states."""

    RUNNING = "RUNNING"
    DEGRADED = "DEGRADED"
    FALLBACK = "FALLBACK"
    SAFE = "SAFE"


@dataclass(frozen=True)
class Transition:
    """One state change.

    Attributes
    ----------
    time_s : float
        Run time of the period, s.
    period : int
        Period index.
    from_state, to_state : State
    cause : str
    """

    time_s: float
    period: int
    from_state: State
    to_state: State
    cause: str


@dataclass(frozen=True)
class SupervisorConfig:
    """Settings of the supervisor.

    Attributes
    ----------
    measurement : MeasurementLimits
        What a plausible reading is.
    max_rate_V_per_s : float
        Largest command slew, V/s (per channel).
    retract_V : tuple of float
        Command of the safe state (inner, outer), V; must lie within the machine's limits.
    retract_rate_V_per_s : float
        Slew of the ramp to ``retract_V``, V/s (never above ``max_rate_V_per_s``).
    hold_periods : int
        Bad periods in a row tolerated by holding the last good command.
    recover_periods : int
        Good periods in a row that bring ``DEGRADED`` back to ``RUNNING``.
    compute_budget_fraction : float
        Share of the period a controller step may take; a later result is discarded.
    history : int
        Rows of past data given to a controller's ``reset``.
    """

    measurement: MeasurementLimits = field(default_factory=MeasurementLimits)
    max_rate_V_per_s: float = 50.0
    retract_V: tuple[float, float] = DEFAULT_RETRACT_V
    retract_rate_V_per_s: float = 20.0
    hold_periods: int = 5
    recover_periods: int = 10
    compute_budget_fraction: float = 0.8
    history: int = 4

    def __post_init__(self) -> None:
        for name in ("max_rate_V_per_s", "retract_rate_V_per_s"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be a positive finite slew, V/s, got {v!r}")
        r = np.asarray(self.retract_V, dtype=float)
        if r.shape != (2,) or not np.all(np.isfinite(r)):
            raise InputError(f"retract_V must be two finite voltages (inner, outer), got {self.retract_V!r}")
        for name in ("hold_periods", "recover_periods", "history"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise InputError(f"{name} must be an integer >= 1, got {v!r}")
        f = float(self.compute_budget_fraction)
        if not (0.0 < f <= 1.0):
            raise InputError(f"compute_budget_fraction must be in (0, 1], got {f!r}")


CallResult = tuple["np.ndarray | None", str, float]


class InlineCall:
    """Run a controller step in the calling thread; a result later than the budget is discarded.

    Parameters
    ----------
    timer : callable, optional
        Returns the time in seconds (default :func:`time.perf_counter`; a simulated clock's
        ``now`` in simulated time).
    """

    def __init__(self, timer: Callable[[], float] | None = None) -> None:
        self.timer = timer or time.perf_counter

    def __call__(
        self, controller: Controller, y_N: np.ndarray, reference_N: np.ndarray, budget_s: float
    ) -> CallResult:
        """Return ``(u or None, fault cause or "", elapsed_s)``."""
        t0 = self.timer()
        try:
            u = controller.step(y_N, reference_N)
        except Exception as exc:  # noqa: BLE001 - any controller failure is a fault, not a crash
            return None, f"controller raised {type(exc).__name__}: {exc}", self.timer() - t0
        elapsed = self.timer() - t0
        if elapsed > budget_s:
            return None, (
                f"controller overran its deadline ({elapsed * 1e3:.2f} ms > {budget_s * 1e3:.2f} ms)"
            ), elapsed
        return u, "", elapsed

    def close(self) -> None:
        """Nothing to release."""


class ThreadedCall:
    """Run controller steps in a worker thread and stop waiting at the budget.

    The loop thus sends a command every period even while a step runs late; a late step's result
    is discarded, and while it still runs the controller counts as faulty.
    """

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="flexmpc-controller")
        self._pending = None

    def __call__(
        self, controller: Controller, y_N: np.ndarray, reference_N: np.ndarray, budget_s: float
    ) -> CallResult:
        """Return ``(u or None, fault cause or "", elapsed_s)``."""
        if self._pending is not None:
            if not self._pending.done():
                return None, "controller still busy with an overrun step", 0.0
            self._pending = None
        t0 = time.perf_counter()
        future = self._pool.submit(controller.step, y_N.copy(), np.array(reference_N, copy=True))
        try:
            u = future.result(timeout=budget_s)
        except FutureTimeout:
            self._pending = future
            return None, (
                f"controller overran its deadline (> {budget_s * 1e3:.2f} ms)"
            ), time.perf_counter() - t0
        except Exception as exc:  # noqa: BLE001
            return None, f"controller raised {type(exc).__name__}: {exc}", time.perf_counter() - t0
        return u, "", time.perf_counter() - t0

    @property
    def busy(self) -> bool:
        """Whether an overrun step is still running in the worker."""
        return self._pending is not None and not self._pending.done()

    def close(self) -> None:
        """Stop the worker (a running step is left to finish on its own)."""
        self._pool.shutdown(wait=False, cancel_futures=True)


_FAULT_STATUSES = frozenset({"nonfinite", "error", "failed"})


class Supervisor:
    """Checks measurements and commands; chooses between primary, hold, fallback and retract.

    Parameters
    ----------
    primary : Controller
        The controller that drives in ``RUNNING``.
    limits_V : array_like, shape (2, 2)
        The machine's per-channel ``[min, max]`` command, V.
    period_s : float
        Control period, s.
    fallback : Controller, optional
        The controller of ``FALLBACK`` (a PID); without one a controller fault goes to ``SAFE``.
    config : SupervisorConfig, optional
    call : callable, optional
        How the primary is run: :class:`InlineCall` (default) or :class:`ThreadedCall`.
    timer : callable, optional
        The clock of the fallback's inline call (default :func:`time.perf_counter`).

    Examples
    --------
    >>> from flexmpc.control import ConstantController
    >>> sup = Supervisor(ConstantController([4.75, 1.0]), [[0, 7], [-3, 4]], 0.01)
    >>> sup.start(np.array([13.0, 13.0]), np.array([4.75, 1.0]))
    >>> u = sup.step(0.0, np.array([13.0, 13.0]), np.full((1, 2), 12.0))
    """

    def __init__(
        self,
        primary: Controller,
        limits_V,
        period_s: float,
        *,
        fallback: Controller | None = None,
        config: SupervisorConfig | None = None,
        call: Callable[..., CallResult] | None = None,
        timer: Callable[[], float] | None = None,
    ) -> None:
        self.config = config or SupervisorConfig()
        lim = np.asarray(limits_V, dtype=float)
        if lim.shape != (2, 2) or not np.all(np.isfinite(lim)) or not np.all(lim[:, 0] < lim[:, 1]):
            raise InputError(f"limits_V must be [[min, max], [min, max]] in V, got {limits_V!r}")
        if not (math.isfinite(period_s) and period_s > 0):
            raise InputError(f"period_s must be a positive period, s, got {period_s!r}")
        retract = np.asarray(self.config.retract_V, dtype=float)
        if np.any(retract < lim[:, 0]) or np.any(retract > lim[:, 1]):
            raise InputError(
                f"retract_V {retract.tolist()} must lie within the command limits {lim.tolist()} V"
            )
        self.primary = primary
        self.fallback = fallback
        self.limits_V = lim
        self.period_s = float(period_s)
        self.retract_V = retract
        self.max_step_V = np.full(2, self.config.max_rate_V_per_s * self.period_s)
        self.retract_step_V = np.full(
            2, min(self.config.retract_rate_V_per_s, self.config.max_rate_V_per_s) * self.period_s
        )
        self.budget_s = self.config.compute_budget_fraction * self.period_s
        self._call = call or InlineCall()
        self._fallback_call = InlineCall(timer)
        self.state = State.SAFE
        self.transitions: list[Transition] = []
        self.fault_counts: dict[str, int] = {}
        self.period = -1
        self.last_fault = ""
        self.last_source = "retract"
        self.last_info: ControllerInfo | None = None
        self.last_solve_time_s = 0.0
        self.arm_refusal = ""
        self._y_hist: deque[np.ndarray] = deque(maxlen=self.config.history)
        self._u_hist: deque[np.ndarray] = deque(maxlen=self.config.history)
        self._last_sent = retract.copy()
        self._last_good_u = retract.copy()
        self._last_good_y: np.ndarray | None = None
        self._last_good_k = -1
        self._last_raw = np.full(2, np.nan)
        self._unchanged = np.zeros(2, dtype=int)
        self._bad = 0
        self._good = 0
        self._bad_is_measurement = False

    # ------------------------------------------------------------------------------ lifecycle
    def start(self, y0_N: np.ndarray, u0_V: np.ndarray, *, armed: bool = True) -> None:
        """Begin a run from the first measurement and the machine's current command.

        Parameters
        ----------
        y0_N : ndarray, shape (2,)
            First reading, N (used only if it passes the checks).
        u0_V : ndarray, shape (2,)
            The command the machine applies now, V (clipped to the limits).
        armed : bool
            Start in ``RUNNING`` (default) or in ``SAFE``.
        """
        u0 = np.asarray(u0_V, dtype=float)
        if u0.shape != (2,) or not np.all(np.isfinite(u0)):
            u0 = self.retract_V.copy()
        u0 = np.clip(u0, self.limits_V[:, 0], self.limits_V[:, 1])
        self._last_sent = u0.copy()
        self._last_good_u = u0.copy()
        y0 = np.asarray(y0_N, dtype=float)
        self._y_hist.clear()
        self._u_hist.clear()
        if y0.shape == (2,) and not check_measurement(y0, None, self.config.measurement):
            self._last_good_y = y0.copy()
            self._last_good_k = self.period
            for _ in range(self.config.history):
                self._y_hist.append(y0.copy())
                self._u_hist.append(u0.copy())
        self._last_raw = y0.copy() if y0.shape == (2,) else np.full(2, np.nan)
        self._unchanged[:] = 0
        if armed:
            if not self.arm(0.0, "run started"):
                self._set_state(0.0, State.SAFE, f"not armed at start: {self.arm_refusal}")
        else:
            self._set_state(0.0, State.SAFE, "started disarmed")

    def arm(self, t_s: float, cause: str = "operator armed") -> bool:
        """Hand control (back) to the primary controller: ``RUNNING``.

        Returns
        -------
        bool
            ``False`` (and no change) when there is no good measurement history to reset the
            controller with, the controller is still busy with a late step, or its ``reset``
            raised.
        """
        refusal = ""
        if len(self._y_hist) < self.config.history:
            refusal = "no good measurement yet"
        elif getattr(self._call, "busy", False):
            refusal = "the controller is still busy with a late step"
        else:
            try:
                self.primary.reset(np.array(self._y_hist), np.array(self._u_hist))
            except Exception as exc:  # noqa: BLE001 - a controller that cannot start is not armed
                refusal = f"controller reset failed: {type(exc).__name__}: {exc}"
        if refusal:
            self.arm_refusal = refusal
            _log.warning("arm refused at %.3f s: %s", t_s, refusal)
            return False
        self._bad = self._good = 0
        self._set_state(t_s, State.RUNNING, cause)
        return True

    def disarm(self, t_s: float, cause: str) -> None:
        """Go to ``SAFE`` (the ramp to the retract command) for ``cause``."""
        if self.state is not State.SAFE:
            self._set_state(t_s, State.SAFE, cause)

    def resync(self, u_applied_V: np.ndarray | None) -> None:
        """After a reconnect: the machine now applies ``u_applied_V``; ramp on from there."""
        if u_applied_V is None:
            return
        u = np.asarray(u_applied_V, dtype=float)
        if u.shape == (2,) and np.all(np.isfinite(u)):
            self._last_sent = np.clip(u, self.limits_V[:, 0], self.limits_V[:, 1])

    def note(self, t_s: float, cause: str) -> None:
        """Record an event that leaves the state as it is (e.g. a reconnect while ``SAFE``)."""
        self.transitions.append(Transition(float(t_s), self.period, self.state, self.state, cause))
        _log.warning("%.3f s: %s: %s", t_s, self.state, cause)

    @property
    def preview_steps(self) -> int:
        """Reference samples the controllers want (the larger of primary and fallback)."""
        p = int(getattr(self.primary, "preview_steps", 1))
        if self.fallback is not None:
            p = max(p, int(getattr(self.fallback, "preview_steps", 1)))
        return max(1, p)

    def close(self) -> None:
        """Release the controller worker, if any."""
        self._call.close()

    @property
    def last_command_V(self) -> np.ndarray:
        """The command sent last, V, shape (2,)."""
        return self._last_sent.copy()

    @property
    def at_retract(self) -> bool:
        """Whether the last command sent is the retract command."""
        return bool(np.all(self._last_sent == self.retract_V))

    # ---------------------------------------------------------------------------------- step
    def step(
        self, t_s: float, y_N: np.ndarray, reference_future_N: np.ndarray, *, stale_periods: int = 0
    ) -> np.ndarray:
        """One period: check ``y_N``, choose and check the command.

        Parameters
        ----------
        t_s : float
            Run time of this period, s.
        y_N : ndarray, shape (2,)
            The reading, N (anything: it is checked).
        reference_future_N : ndarray, shape (P, 2)
            Reference preview, N.
        stale_periods : int
            Periods the machine's measurement counter has not advanced.

        Returns
        -------
        ndarray, shape (2,)
            The command to send, V: finite, within the limits and the rate limit.
        """
        self.period += 1
        cfg = self.config
        try:
            y = np.asarray(y_N, dtype=float).reshape(2)
        except (TypeError, ValueError):
            y = np.full(2, np.nan)
        same = y == self._last_raw
        self._unchanged = np.where(same, self._unchanged + 1, 0)
        self._last_raw = y.copy()
        fault = check_measurement(
            y, self._last_good_y, cfg.measurement, unchanged_periods=self._unchanged,
            stale_periods=stale_periods, previous_age_periods=self.period - self._last_good_k,
        )
        if not fault:
            self._last_good_y = y.copy()
            self._last_good_k = self.period
            self._y_hist.append(y.copy())
        self.last_fault = f"measurement: {fault}" if fault else ""
        self.last_info = None
        self.last_solve_time_s = 0.0
        step_V = self.max_step_V
        if self.state is State.SAFE:
            want, self.last_source, step_V = self.retract_V, "retract", self.retract_step_V
        elif fault:
            want = self._on_bad(t_s, self.last_fault, measurement=True)
        else:
            ctrl = self.primary if self.state is not State.FALLBACK else self.fallback
            call = self._call if self.state is not State.FALLBACK else self._fallback_call
            preview = max(1, int(getattr(ctrl, "preview_steps", 1)))
            r = np.asarray(reference_future_N, dtype=float)[:preview]
            u, cause, elapsed = call(ctrl, y, r, self.budget_s)
            self.last_solve_time_s = elapsed
            self.last_info = getattr(ctrl, "last_info", None)
            if not cause:
                u = np.asarray(u, dtype=float)
                if u.shape != (2,) or not np.all(np.isfinite(u)):
                    cause = "controller returned a non-finite or wrongly shaped command"
                elif self.last_info is not None and self.last_info.status in _FAULT_STATUSES:
                    cause = f"controller status {self.last_info.status!r}"
            if cause:
                self.last_fault = cause
                want = self._on_bad(t_s, cause, measurement=False)
            else:
                want = u
                self._on_good(t_s)
                self.last_source = "primary" if ctrl is self.primary else "fallback"
                self._last_good_u = limit_command(
                    want, self._last_sent, self.limits_V, self.max_step_V
                )
            if self.state is State.SAFE:
                want, self.last_source, step_V = self.retract_V, "retract", self.retract_step_V
        u_out = limit_command(np.asarray(want, dtype=float), self._last_sent, self.limits_V, step_V)
        if not np.all(np.isfinite(u_out)):  # cannot happen; the last line of defence
            u_out = self._last_sent.copy()
        self._last_sent = u_out
        self._u_hist.append(u_out.copy())
        return u_out.copy()

    def _on_good(self, t_s: float) -> None:
        self._bad = 0
        self._good += 1
        if self.state is State.DEGRADED and self._good >= self.config.recover_periods:
            self._set_state(t_s, State.RUNNING, f"recovered after {self._good} good periods")

    def _on_bad(self, t_s: float, cause: str, *, measurement: bool) -> np.ndarray:
        kind = cause.split(": ", 1)[-1] if measurement else "controller"
        self.fault_counts[kind] = self.fault_counts.get(kind, 0) + 1
        self._good = 0
        self._bad += 1
        self.last_source = "hold"
        if self.state is State.RUNNING:
            self._set_state(t_s, State.DEGRADED, cause)
        elif self._bad >= self.config.hold_periods:
            why = f"{cause} ({self._bad} bad periods in a row)"
            if self.state is State.DEGRADED and not measurement and self.fallback is not None:
                self._enter_fallback(t_s, why)
            else:
                self._set_state(t_s, State.SAFE, why)
        return self._last_good_u

    def _enter_fallback(self, t_s: float, cause: str) -> None:
        assert self.fallback is not None
        try:
            if len(self._y_hist) >= self.config.history:
                self.fallback.reset(np.array(self._y_hist), np.array(self._u_hist))
            else:
                raise RuntimeError("no measurement history")
        except Exception as exc:  # noqa: BLE001
            self._set_state(t_s, State.SAFE, f"{cause}; fallback reset failed: {exc}")
            return
        self._bad = self._good = 0
        self._set_state(t_s, State.FALLBACK, cause)

    def _set_state(self, t_s: float, new: State, cause: str) -> None:
        old = self.state
        self.transitions.append(Transition(float(t_s), self.period, old, new, cause))
        level = logging.INFO if new is State.RUNNING else logging.WARNING
        _log.log(level, "%.3f s: %s -> %s: %s", t_s, old, new, cause)
        self.state = new
