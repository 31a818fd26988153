"""The safety supervisor between the controller and the machine.

Every period it checks the measurement, runs the primary controller (or the fallback), checks the
command and sends one command, always finite, within the limits and within the rate limit.  States:

* ``RUNNING``: the primary controller drives.
* ``DEGRADED``: a bad measurement or a failed controller step (exception, non-finite command,
  deadline overrun); the last good command is held.  Back to ``RUNNING`` after
  ``recover_periods`` good periods; after ``hold_s`` of bad periods in a row, a controller fault
  leads to ``FALLBACK`` (or ``SAFE`` without a fallback) and a measurement fault to ``SAFE``.
  Tracking loss (the RMS error of an end over the last ``tracking_time_s`` above
  ``tracking_error_N``, also while the set point moves) and a loop delay off its design value
  (more than ``loop_delay.max_off`` of the last ``loop_delay.window`` periods) go through
  ``DEGRADED`` straight to ``FALLBACK``.
* ``FALLBACK``: the fallback controller (a PID) drives; it stays there until an operator arms;
  ``hold_s`` of bad periods in a row, tracking loss or the loop delay still off lead to
  ``SAFE``.
* ``SAFE``: after a fault, a ramp at ``retract_rate_V_per_s`` to the retract command, which lifts
  the roller off the web.  Only :meth:`Supervisor.arm` leaves it: the supervisor never re-arms by
  itself.
* ``DISARMED``: the same ramp to the retract command, after a commanded stop (no fault).

With an :class:`~flexmpc.runtime.engagement.EngagementConfig`, arming goes through ``APPROACH``
(touchdown of each end, then a bumpless hand-over) to ``RUNNING`` with a rate-limited set point,
and a commanded stop through ``LIFTOFF`` (the force ramped down) to ``DISARMED``; a loss of
contact while in contact, or a fault the machine reports (``stroke_limit``), is ``SAFE``.

The history given to a controller's ``reset`` holds one row per period, the reading and the
command sent in that period side by side; arming needs ``history`` good readings in a row.  When
the driving controller was not stepped during a measurement fault, it is reset from that history
before it drives again, so its lags do not slip.

Every transition is recorded (:attr:`Supervisor.transitions`) and logged with its cause.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field

import numpy as np

from flexmpc._limits import RETRACT_V
from flexmpc._validate import check_int, check_number
from flexmpc.control.protocol import Controller, ControllerInfo
from flexmpc.errors import InputError
from flexmpc.runtime.checks import MeasurementLimits, check_measurement, limit_command
from flexmpc.runtime.decision import (
    ENGAGED_STATES,
    TRANSITIONS,
    EngagementRecord,
    PeriodDecision,
    State,
    Transition,
)
from flexmpc.runtime.engagement import Approach, EngagementConfig, SetpointShaper
from flexmpc.runtime.loop_delay import LoopDelayWatch, LoopDelayWindow
from flexmpc.runtime.model_fit import ModelFitCheck
from flexmpc.runtime.tracking import TrackingWindow

__all__ = [
    "State",
    "Transition",
    "PeriodDecision",
    "SupervisorConfig",
    "Supervisor",
    "InlineCall",
    "ThreadedCall",
    "DEFAULT_RETRACT_V",
]

_log = logging.getLogger("flexmpc.runtime")

#: The twin's retract command (inner, outer), V: lifts the print roller off the web.
DEFAULT_RETRACT_V: tuple[float, float] = RETRACT_V


#: States whose command is the ramp to the retract command.
_RETRACTING = frozenset({State.SAFE, State.DISARMED})
#: States in which the roller is commanded in contact (a loss of contact is a web break).
_IN_CONTACT = frozenset({State.RUNNING, State.DEGRADED, State.FALLBACK, State.LIFTOFF})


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
    hold_s : float
        Time of bad periods in a row (a stale, stalled or implausible measurement, a failed
        controller step) ridden through by holding the last good command, s (0.1 s: ten
        periods at 10 ms, longer than a stall of the link a healthy machine shows, short
        against the time a held command takes to spoil a print).
    hold_periods : int, optional
        The same as a number of periods; overrides ``hold_s`` where given.
    recover_periods : int
        Good periods in a row that bring ``DEGRADED`` back to ``RUNNING``.
    compute_budget_fraction : float
        Share of the period a controller step may take; a later result is discarded.
    history : int
        Rows of past data given to a controller's ``reset``.
    tracking_error_N : float
        Tracking loss: the RMS of (set point - force) at an end over the last
        ``tracking_time_s`` above this, N (0.5 N: four times the 0.12 N a printed line
        tolerates in the paper's Table II spread, far above the noise).  Judged in ``RUNNING``
        and ``FALLBACK``, also while the set point moves; never in ``APPROACH`` or ``LIFTOFF``.
    tracking_time_s : float
        The window, s (1 s: a hundred periods, longer than a working controller's error after a
        rate-limited set-point move, short enough to catch an oscillation within 2 s).
    tracking_loss : bool
        Whether tracking loss is a fault at all (off for benchmarks that must see it).
    reidentify_share : float
        A "re-identify" warning when the controller's input-disturbance estimate passes this
        share of an actuator's range (0.25: a quarter of the 7 V span, 1.75 V, is far beyond the
        temperature drift of a shift, and a stamp that changed that much prints wrong before the
        controller runs out of authority).
    loop_delay : LoopDelayWindow
        The rule on the measured loop delay (more than ``max_off`` of the last ``window``
        periods off the design delay is a fault).
    engagement : EngagementConfig, optional
        Touchdown, hand-over and lift-off (``None``: arming hands over at once, as before).
    """

    # Declarations alike in shape to BenchConfig's fields (deliberate: data, not logic); the
    # ranges are checked below by flexmpc._validate.
    measurement: MeasurementLimits = field(default_factory=MeasurementLimits)
    max_rate_V_per_s: float = 50.0
    retract_V: tuple[float, float] = DEFAULT_RETRACT_V
    retract_rate_V_per_s: float = 20.0
    hold_s: float = 0.1
    hold_periods: int | None = None
    recover_periods: int = 10
    compute_budget_fraction: float = 0.8
    history: int = 4
    tracking_error_N: float = 0.5
    tracking_time_s: float = 1.0
    tracking_loss: bool = True
    reidentify_share: float = 0.25
    loop_delay: LoopDelayWindow = field(default_factory=LoopDelayWindow)
    engagement: EngagementConfig | None = None

    def __post_init__(self) -> None:
        for name in ("tracking_error_N", "tracking_time_s", "hold_s",
                     "max_rate_V_per_s", "retract_rate_V_per_s"):
            check_number(name, getattr(self, name), 0.0, low_open=True)
        r = np.asarray(self.retract_V, dtype=float)
        if r.shape != (2,) or not np.all(np.isfinite(r)):
            raise InputError(f"retract_V must be two finite voltages (inner, outer), got {self.retract_V!r}")
        for name in ("recover_periods", "history"):
            check_int(name, getattr(self, name), 1)
        if self.hold_periods is not None:
            check_int("hold_periods", self.hold_periods, 1)
        if not isinstance(self.loop_delay, LoopDelayWindow):
            raise InputError(f"loop_delay must be a LoopDelayWindow, got {self.loop_delay!r}",
                             param="loop_delay")
        check_number("compute_budget_fraction", self.compute_budget_fraction, 0.0, 1.0,
                     low_open=True)

    def hold_periods_at(self, period_s: float) -> int:
        """Bad periods in a row ridden through at the period ``period_s``: ``hold_periods``
        where given, else ``hold_s`` in periods (at least 1)."""
        if self.hold_periods is not None:
            return int(self.hold_periods)
        return max(1, int(round(self.hold_s / period_s)))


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


#: Controller statuses that are faults (the command is not used).  ``extrapolating`` and
#: ``saturated`` are not: the controller still controls; they are counted in ``status_counts``,
#: and where they cost tracking, the tracking-loss rule acts.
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
    fit_check : ModelFitCheck, optional
        With engagement settings: the hand-over waits for the model's one-step fit on the first
        contact data and is refused (``SAFE``) when the model does not fit.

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
        fit_check: ModelFitCheck | None = None,
    ) -> None:
        self.config = config or SupervisorConfig()
        self.fit_check = fit_check
        self._fit_rows: list[tuple[np.ndarray, np.ndarray]] = []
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
        self.hold_periods = self.config.hold_periods_at(self.period_s)
        #: The measured loop delay: design, histogram and fault rule (the controller's design
        #: delay set by the runner, :meth:`LoopDelayWatch.expect`).
        self.loop_delay = LoopDelayWatch(None, self.config.loop_delay)
        self.engagement = self.config.engagement
        self._call = call or InlineCall()
        self._fallback_call = InlineCall(timer)
        self.state = State.SAFE
        self.transitions: list[Transition] = []
        self.fault_counts: dict[str, int] = {}
        self.status_counts: dict[str, int] = {}
        self.period = -1
        self.last_fault = ""
        self.last_source = "retract"
        self.last_info: ControllerInfo | None = None
        self.last_solve_time_s = 0.0
        self.last_setpoint_N = np.full(2, np.nan)
        self.arm_refusal = ""
        #: The engagement of the last arming (None before the first with engagement settings).
        self.engagement_record: EngagementRecord | None = None
        self._reported = 0  # transitions already handed out with a decision
        self._scheduled_delay: int | None = None  # the loop delay the controllers were told
        h = self.config.history
        self._y_hist: deque[np.ndarray] = deque(maxlen=h)
        self._u_hist: deque[np.ndarray] = deque(maxlen=h)
        self._good_run = 0
        self._slipped = False
        self._last_sent = retract.copy()
        self._last_good_u = retract.copy()
        self._last_good_y: np.ndarray | None = None
        self._last_good_k = -1
        self._last_raw = np.full(2, np.nan)
        self._unchanged = np.zeros(2, dtype=int)
        self._bad = 0
        self._good = 0
        self._approach: Approach | None = None
        self._shaper: SetpointShaper | None = None
        self._liftoff_cause = ""
        self._tracking = TrackingWindow(
            max(1, int(round(self.config.tracking_time_s / self.period_s))))
        self._lost_periods = 0
        self._liftoff_reached_s: float | None = None
        self._liftoff_near = 0
        self._drift_warned = False
        self._liftoff_fb = False
        self.warnings: list[dict] = []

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
            Arm at once (default) or start ``DISARMED``.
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
        self._good_run = 0
        if y0.shape == (2,) and not check_measurement(y0, None, self.config.measurement):
            self._last_good_y = y0.copy()
            self._last_good_k = self.period
            for _ in range(self.config.history):
                self._push_history(y0, u0, good=True)
        self._last_raw = y0.copy() if y0.shape == (2,) else np.full(2, np.nan)
        self._unchanged[:] = 0
        if armed:
            if not self.arm(0.0, "run started"):
                self._set_state(0.0, State.SAFE, f"not armed at start: {self.arm_refusal}")
        else:
            self._set_state(0.0, State.DISARMED, "started disarmed")

    def arm(self, t_s: float, cause: str = "operator armed") -> bool:
        """Hand control (back) to the primary controller.

        Without engagement settings this is ``RUNNING`` at once; with them, from ``SAFE`` or
        ``DISARMED`` it is ``APPROACH`` (touchdown first), and from a state in contact
        ``RUNNING``.

        Returns
        -------
        bool
            ``False`` (and no change) when there are not ``history`` good readings in a row to
            reset the controller with, the controller is still busy with a late step, or its
            ``reset`` raised.
        """
        refusal = self.arm_blocker
        if not refusal and self.engagement is not None \
                and self.state in (*_RETRACTING, State.APPROACH):
            self._bad = self._good = 0
            self._approach = Approach(self.engagement, self.period_s, self._last_sent, t_s)
            self._fit_rows = []
            self._shaper = None
            self.engagement_record = EngagementRecord(armed_s=float(t_s))
            self._set_state(t_s, State.APPROACH, cause)
            return True
        if not refusal:
            refusal = self._reset_primary()
        if refusal:
            self.arm_refusal = refusal
            _log.warning("arm refused at %.3f s: %s", t_s, refusal)
            return False
        self._bad = self._good = 0
        self._tracking.clear()
        self.loop_delay.clear_window()
        self._set_state(t_s, State.RUNNING, cause)
        return True

    @property
    def arm_blocker(self) -> str:
        """Why :meth:`arm` would be refused now, ``""`` when it would not (a controller whose
        ``reset`` raises is refused by :meth:`arm` alone)."""
        if self._good_run < self.config.history:
            return ("no good measurement yet" if self._last_good_y is None else
                    f"only {self._good_run} good readings in a row, {self.config.history} needed")
        if getattr(self._call, "busy", False):
            return "the controller is still busy with a late step"
        return ""

    def _reset_primary(self) -> str:
        """Reset the primary from the history; the refusal, or ``""``."""
        try:
            self.primary.reset(np.array(self._y_hist), np.array(self._u_hist))
        except Exception as exc:  # noqa: BLE001 - a controller that cannot start is not armed
            return f"controller reset failed: {type(exc).__name__}: {exc}"
        self._slipped = False
        return ""

    def disarm(self, t_s: float, cause: str, *, fault: bool = True) -> None:
        """Ramp to the retract command: ``SAFE`` for a fault, ``DISARMED`` for a commanded stop."""
        new = State.SAFE if fault else State.DISARMED
        if self.state is not new and not (self.state is State.SAFE and not fault):
            self._set_state(t_s, new, cause)

    def lift_off(self, t_s: float, cause: str) -> bool:
        """Begin a commanded lift-off: the set point ramps down, then the retract ramp.

        Returns
        -------
        bool
            ``True`` when a lift-off began (engagement settings, a controller driving); otherwise
            the supervisor disarms at once and it is ``False``.
        """
        if self.engagement is None or self.state not in (
            State.RUNNING, State.DEGRADED, State.FALLBACK
        ) or (self.state is not State.FALLBACK and not self.tracks):
            self.disarm(t_s, cause, fault=False)
            return False
        if self._shaper is None:
            start = self._last_good_y if self._last_good_y is not None else np.zeros(2)
            self._shaper = SetpointShaper(self.engagement.setpoint_rate_N_per_s, self.period_s,
                                          start)
        self._liftoff_cause = cause
        self._liftoff_reached_s = None
        self._liftoff_fb = self.state is State.FALLBACK
        self._set_state(t_s, State.LIFTOFF, cause)
        return True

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
    def tracks(self) -> bool:
        """Whether the primary controller follows the reference (an open-loop constant command
        does not: no tracking is judged, and it lifts off by the retract ramp alone)."""
        return bool(getattr(self.primary, "tracks_reference", True))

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

    @property
    def history(self) -> tuple[np.ndarray, np.ndarray]:
        """The rows a controller would be reset with: readings (h, 2) N and commands (h, 2) V."""
        return np.array(self._y_hist), np.array(self._u_hist)

    # ---------------------------------------------------------------------------------- step
    def step(
        self, t_s: float, y_N: np.ndarray, reference_future_N: np.ndarray, *,
        stale_periods: int = 0, machine_fault: str = "", loop_delay_periods: int | None = None,
    ) -> PeriodDecision:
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
        machine_fault : str
            A fault the machine reports (e.g. ``"stroke_limit"``); ``""`` when none.
        loop_delay_periods : int or None
            This reading's measured loop delay (:mod:`flexmpc.runtime.loop_delay`), periods;
            ``None`` where not measured.

        Returns
        -------
        PeriodDecision
            The command to send (finite, within the limits and the rate limit), the state, what
            chose the command, the fault, the set point, the controller's report, the
            transitions since the last decision and whether the period counts as engaged.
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
        self.last_fault = f"measurement: {fault}" if fault else ""
        self.last_info = None
        self.last_solve_time_s = 0.0
        step_V = self.max_step_V
        if machine_fault and self.state is not State.SAFE:
            self.fault_counts["machine"] = self.fault_counts.get("machine", 0) + 1
            self._set_state(t_s, State.SAFE, f"machine fault: {machine_fault}")
        delay_fault = self.loop_delay.update(loop_delay_periods)
        if self.loop_delay.design_periods not in (None, self._scheduled_delay):
            self._schedule_delay(t_s, self.loop_delay.design_periods)
        if delay_fault and self.loop_delay.mismatch:
            self.fault_counts["loop_delay_mismatch"] = 1
            self.last_fault = delay_fault
            if self.state is not State.SAFE:
                self._set_state(t_s, State.SAFE, delay_fault)
        elif delay_fault and self.state not in (*_RETRACTING, State.LIFTOFF):
            self.fault_counts["loop_delay"] = self.fault_counts.get("loop_delay", 0) + 1
            self.loop_delay.clear_window()
            self.last_fault = delay_fault
            self._escalate(t_s, delay_fault)
        lo, hi = cfg.measurement.range_N
        if self.state in _IN_CONTACT and np.all(np.isfinite(y)) and np.all((y >= lo) & (y <= hi)):
            self._check_contact(t_s, y)  # a plausible drop to zero is a loss, not a spike
        if self.state in _RETRACTING:
            want = self._retract_ramp()
            step_V = self.retract_step_V
        elif fault:
            if self.state in (State.RUNNING, State.DEGRADED, State.FALLBACK, State.LIFTOFF):
                self._slipped = True
            want = self._on_bad(t_s, self.last_fault, measurement=True)
        elif self.state is State.APPROACH:
            want = self._approach_step(t_s, y)
        elif self._slipped and not self._resync_driver(t_s):
            want, self.last_source = self._last_good_u, "hold"
        else:
            want = self._control_step(t_s, y, reference_future_N)
        if self.state in _RETRACTING:
            want = self._retract_ramp()
            step_V = self.retract_step_V
        u_out = limit_command(np.asarray(want, dtype=float), self._last_sent, self.limits_V, step_V)
        if not np.all(np.isfinite(u_out)):  # cannot happen; the last line of defence
            u_out = self._last_sent.copy()
        self._last_sent = u_out
        ap = self._approach
        if self.state is State.APPROACH and ap is not None and ap.touched.all() and not fault \
                and self.fit_check is not None:
            self._fit_rows.append((y.copy(), u_out.copy()))
            del self._fit_rows[: max(0, len(self._fit_rows) - 20 * self.fit_check.samples)]
        self._push_history(y if not fault else self._last_good_y, u_out, good=not fault)
        return self._decision(u_out.copy())

    def decision_without_step(self) -> PeriodDecision:
        """The decision of a period in which no step ran (the machine unreachable): the last
        command sent, the state now and the transitions since the last decision."""
        return self._decision(self._last_sent.copy())

    @property
    def engaged(self) -> bool:
        """Whether a period now counts as engaged: a controller drives (RUNNING, DEGRADED,
        FALLBACK) and, with engagement settings, the set point has reached the reference since
        the last arming."""
        if self.state not in ENGAGED_STATES:
            return False
        if self.engagement is None:
            return self.state is State.RUNNING
        return self.engagement_record is not None and self.engagement_record.engaged

    def _decision(self, u_V: np.ndarray) -> PeriodDecision:
        new = tuple(self.transitions[self._reported:])
        self._reported = len(self.transitions)
        return PeriodDecision(u_V, self.state, self.last_source, self.last_fault,
                              self.last_setpoint_N.copy(), self.last_info,
                              self.last_solve_time_s, new, self.engaged)

    # ------------------------------------------------------------------------------- pieces
    def _schedule_delay(self, t_s: float, delay_periods: int) -> None:
        """Tell the controllers that follow the loop delay (``set_loop_delay``,
        :class:`~flexmpc.runtime.delay_scheduled.DelayScheduled`) the delay the run has
        established; a change of settings is noted."""
        self._scheduled_delay = delay_periods
        y_hist, u_hist = np.array(self._y_hist), np.array(self._u_hist)
        for role, ctrl in (("primary", self.primary), ("fallback", self.fallback)):
            follow = getattr(ctrl, "set_loop_delay", None)
            if follow is not None and follow(delay_periods, y_hist, u_hist):
                label = getattr(ctrl, "settings_label", "")
                self.note(t_s, f"{role}: the settings for a loop delay of {delay_periods} "
                               f"period(s){f' ({label})' if label else ''}")

    def _retract_ramp(self) -> np.ndarray:
        self.last_source = "retract"
        self.last_setpoint_N = np.full(2, np.nan)
        return self.retract_V

    def _push_history(self, y: np.ndarray | None, u: np.ndarray, *, good: bool) -> None:
        """One row per period: the reading used (the last good one on a bad period) and the
        command sent, side by side."""
        yy = np.full(2, np.nan) if y is None else np.asarray(y, dtype=float).copy()
        self._y_hist.append(yy)
        self._u_hist.append(np.asarray(u, dtype=float).copy())
        self._good_run = self._good_run + 1 if good else 0

    def _resync_driver(self, t_s: float) -> bool:
        """After a measurement fault: reset the driving controller from the aligned history once
        it holds ``history`` good readings; ``False`` while it does not yet."""
        if self._good_run < self.config.history:
            return False
        fb = self.state is State.FALLBACK or (self.state is State.LIFTOFF and self._liftoff_fb)
        ctrl = self.fallback if fb else self.primary
        try:
            ctrl.reset(np.array(self._y_hist), np.array(self._u_hist))
        except Exception as exc:  # noqa: BLE001
            self._set_state(t_s, State.SAFE, f"controller reset after a measurement fault: {exc}")
            return False
        self._slipped = False
        return True

    def _check_contact(self, t_s: float, y: np.ndarray) -> None:
        eng = self.engagement
        if eng is None:
            return
        self._lost_periods = self._lost_periods + 1 if np.all(y < eng.loss_N) else 0
        if self._lost_periods >= eng.loss_periods:
            self.fault_counts["loss_of_contact"] = self.fault_counts.get("loss_of_contact", 0) + 1
            self._set_state(
                t_s, State.SAFE,
                f"loss of contact (web break?): both forces below {eng.loss_N} N for "
                f"{self._lost_periods} periods while in contact ({y[0]:.2f} / {y[1]:.2f} N)",
            )
            self._lost_periods = 0

    def _approach_step(self, t_s: float, y: np.ndarray) -> np.ndarray:
        ap = self._approach
        assert ap is not None and self.engagement is not None
        self.last_source = "approach"
        if t_s - ap.t_start_s > self.engagement.approach_timeout_s:
            self._set_state(t_s, State.SAFE, (
                f"no hand-over within {self.engagement.approach_timeout_s} s of arming "
                f"(touched: {ap.touched.tolist()}, force {y[0]:.2f} / {y[1]:.2f} N)"
            ))
            return self.retract_V
        u = ap.step(t_s, y)
        self._last_good_u = u
        self.last_setpoint_N = np.full(2, ap.target_N)
        rec = self.engagement_record
        assert rec is not None
        rec.touchdown(ap.contact_s, ap.overshoot_N)
        if not ap.done:
            return u
        if self.fit_check is not None and rec.model_fit is None:
            rows = self._fit_rows
            verdict = self.fit_check.evaluate(np.array([r[0] for r in rows] + [y]),
                                              np.array([r[1] for r in rows] + [u]))
            if verdict is None:
                return u  # hold at the hand-over force until the fit is known
            rec.model_fit = verdict
            if not verdict["fits"]:
                self._set_state(t_s, State.SAFE, (
                    f"model does not fit the machine: one-step RMSE "
                    f"{verdict['one_step_rmse_N']:.3f} N over {verdict['samples']} readings of "
                    f"contact, {verdict['recorded_one_step_rmse_N']:.3f} N at identification "
                    f"(limit {verdict['limit_N']:.3f} N)"
                ))
                return self.retract_V
        y_hist, u_hist = np.array(self._y_hist), np.array(self._u_hist)
        y_hist[-1], u_hist[-1] = y, u  # this period's reading and command, side by side
        try:
            self.primary.reset(y_hist, u_hist)
        except Exception as exc:  # noqa: BLE001
            self._set_state(t_s, State.SAFE, f"hand-over refused: controller reset failed: {exc}")
            return self.retract_V
        self._slipped = False
        self._shaper = SetpointShaper(self.engagement.setpoint_rate_N_per_s, self.period_s, y)
        rec.handover_s = float(t_s)
        rec.handover_force_N = [float(v) for v in y]
        self._bad = self._good = 0
        self._tracking.clear()
        self._set_state(t_s, State.RUNNING, (
            f"hand-over at {y[0]:.2f} / {y[1]:.2f} N (contact at "
            f"{ap.contact_s[0]:.2f} / {ap.contact_s[1]:.2f} s)"
        ))
        self._approach = None
        return u

    def _setpoint(self, t_s: float, reference_future_N: np.ndarray) -> np.ndarray:
        """The set point preview the controller gets: the reference, or its shaped form."""
        r = np.asarray(reference_future_N, dtype=float)
        eng = self.engagement
        if self._shaper is not None and eng is not None:
            if self.state is State.LIFTOFF:
                r = np.full_like(r, eng.liftoff_N)
            rs = self._shaper.shape(r)
            rec = self.engagement_record
            if rec is not None and not rec.engaged and rec.handover_s is not None \
                    and self._shaper.reached(r[0]) and self.state is not State.LIFTOFF:
                rec.engaged_s = float(t_s)
        else:
            rs = r
        self.last_setpoint_N = rs[0].copy()
        return rs

    def _control_step(self, t_s: float, y: np.ndarray, reference_future_N: np.ndarray):
        fb = self.state is State.FALLBACK or (self.state is State.LIFTOFF and self._liftoff_fb)
        ctrl = self.fallback if fb else self.primary
        call = self._fallback_call if fb else self._call
        target_now = self.last_setpoint_N.copy()  # the set point this reading answers
        rs = self._setpoint(t_s, reference_future_N)
        preview = max(1, int(getattr(ctrl, "preview_steps", 1)))
        u, cause, elapsed = call(ctrl, y, rs[:preview], self.budget_s)
        self.last_solve_time_s = elapsed
        self.last_info = getattr(ctrl, "last_info", None)
        if self.last_info is not None:
            st = str(self.last_info.status)
            self.status_counts[st] = self.status_counts.get(st, 0) + 1
        if not cause:
            u = np.asarray(u, dtype=float)
            if u.shape != (2,) or not np.all(np.isfinite(u)):
                cause = "controller returned a non-finite or wrongly shaped command"
            elif self.last_info is not None and self.last_info.status in _FAULT_STATUSES:
                cause = f"controller status {self.last_info.status!r}"
        if cause:
            self.last_fault = cause
            return self._on_bad(t_s, cause, measurement=False)
        self._on_good(t_s)
        self.last_source = "primary" if ctrl is self.primary else "fallback"
        self._last_good_u = limit_command(u, self._last_sent, self.limits_V, self.max_step_V)
        if self.state in (State.RUNNING, State.FALLBACK):
            self._check_tracking(t_s, y, target_now)
        elif self.state is State.LIFTOFF:
            self._check_liftoff(t_s, y)
        self._check_drift(t_s)
        return u

    def _check_liftoff(self, t_s: float, y: np.ndarray) -> None:
        eng = self.engagement
        assert eng is not None and self._shaper is not None
        if not self._shaper.reached(np.full(2, eng.liftoff_N)):
            return
        if self._liftoff_reached_s is None:
            self._liftoff_reached_s = float(t_s)
            self._liftoff_near = 0
        near = bool(np.all(np.abs(y - eng.liftoff_N) <= eng.handover_tolerance_N))
        self._liftoff_near = self._liftoff_near + 1 if near else 0
        if self._liftoff_near >= eng.liftoff_hold_periods:
            self._set_state(t_s, State.DISARMED, f"lifted off: {self._liftoff_cause}")
        elif t_s - self._liftoff_reached_s >= eng.liftoff_wait_s:
            msg = (f"lift-off ended by its timeout: the force {y[0]:.2f} / {y[1]:.2f} N did not "
                   f"stay within {eng.handover_tolerance_N} N of {eng.liftoff_N} N for "
                   f"{eng.liftoff_hold_periods} periods within {eng.liftoff_wait_s} s")
            self.warnings.append({"time_s": float(t_s), "kind": "lift-off timeout",
                                  "message": msg})
            _log.warning("%.3f s: %s", t_s, msg)
            self._set_state(t_s, State.DISARMED, f"lifted off: {self._liftoff_cause} ({msg})")

    def _check_drift(self, t_s: float) -> None:
        """Warn once when the controller's input-disturbance estimate passes
        ``reidentify_share`` of the actuator range: the machine has moved off the model."""
        info = self.last_info
        if info is None or self._drift_warned:
            return
        d = info.extra.get("input_disturbance_V") if isinstance(info.extra, dict) else None
        if d is None:
            return
        d = np.abs(np.asarray(d, dtype=float).reshape(-1)[:2])
        span = self.limits_V[:, 1] - self.limits_V[:, 0]
        share = d / span
        if np.any(share > self.config.reidentify_share):
            self._drift_warned = True
            msg = (
                f"re-identify: the disturbance estimate {d[0]:.2f} / {d[1]:.2f} V is "
                f"{100 * share.max():.0f} % of the actuator range (warning above "
                f"{100 * self.config.reidentify_share:.0f} %): a worn or changed stamp?"
            )
            self.warnings.append({"time_s": float(t_s), "kind": "re-identify", "message": msg})
            _log.warning("%.3f s: %s", t_s, msg)

    def _check_tracking(self, t_s: float, y: np.ndarray, target_N: np.ndarray) -> None:
        """Tracking loss: the RMS error of an end over the last ``tracking_time_s`` above
        ``tracking_error_N`` (RUNNING: to FALLBACK; FALLBACK: to SAFE)."""
        cfg = self.config
        if not cfg.tracking_loss or not np.all(np.isfinite(target_N)) or not self.tracks:
            return
        rms = self._tracking.update(target_N - y)
        if rms is None or not np.any(rms > cfg.tracking_error_N):
            return
        self.fault_counts["tracking_loss"] = self.fault_counts.get("tracking_loss", 0) + 1
        cause = (
            f"tracking loss: RMS error {rms[0]:.2f} / {rms[1]:.2f} N over the last "
            f"{cfg.tracking_time_s} s, above {cfg.tracking_error_N} N"
        )
        self.last_fault = cause
        self._tracking.clear()
        self._escalate(t_s, cause)

    def _escalate(self, t_s: float, cause: str) -> None:
        """A fault the fallback may ride out (tracking loss, the loop delay): from RUNNING
        through DEGRADED to FALLBACK (SAFE without one); from any other state SAFE."""
        if self.state is State.RUNNING:
            self._set_state(t_s, State.DEGRADED, cause)
            if self.fallback is not None:
                self._enter_fallback(t_s, cause)
            else:
                self._set_state(t_s, State.SAFE, f"{cause}; no fallback")
        elif self.state is State.FALLBACK:
            self._set_state(t_s, State.SAFE, f"{cause}; the fallback did not help")
        else:
            self._set_state(t_s, State.SAFE, cause)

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
        elif self._bad >= self.hold_periods:
            why = f"{cause} ({self._bad} bad periods in a row)"
            if self.state is State.DEGRADED and not measurement and self.fallback is not None:
                self._enter_fallback(t_s, why)
            else:
                self._set_state(t_s, State.SAFE, why)
        return self._last_good_u

    def _enter_fallback(self, t_s: float, cause: str) -> None:
        assert self.fallback is not None
        try:
            if self._good_run >= 1 and len(self._y_hist) >= self.config.history:
                y_hist = np.array(self._y_hist)
                if not np.all(np.isfinite(y_hist)):
                    raise RuntimeError("no full measurement history")
                self.fallback.reset(y_hist, np.array(self._u_hist))
            else:
                raise RuntimeError("no measurement history")
        except Exception as exc:  # noqa: BLE001
            self._set_state(t_s, State.SAFE, f"{cause}; fallback reset failed: {exc}")
            return
        self._bad = self._good = 0
        self._slipped = False
        self._tracking.clear()
        self._set_state(t_s, State.FALLBACK, cause)

    def _set_state(self, t_s: float, new: State, cause: str) -> None:
        old = self.state
        if new not in TRANSITIONS[old]:  # a defect of the supervisor, never of its input
            raise RuntimeError(f"supervisor: no transition {old} -> {new} ({cause})")
        self.transitions.append(Transition(float(t_s), self.period, old, new, cause))
        level = logging.INFO if new in (State.RUNNING, State.APPROACH, State.DISARMED) else logging.WARNING
        _log.log(level, "%.3f s: %s -> %s: %s", t_s, old, new, cause)
        self.state = new
