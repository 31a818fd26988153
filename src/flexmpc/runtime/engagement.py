"""Touchdown, engagement and lift-off: how the supervisor brings the roller into contact and out.

The supervisor arms into ``APPROACH``: each end's command ramps up at ``approach_rate_V_per_s``
until that end reads more than ``contact_N`` for ``contact_periods`` periods in a row; a touched
end then holds its force at ``contact_N`` by a slow integral law (so that a tilted roller does not
overload the end that touched first) until the other end has touched too.  Both ends then move
together to ``handover_N`` at ``setpoint_rate_N_per_s`` and the primary controller is reset from
the measured history (bumpless) at the measured force; its set point then moves from the measured
force to the reference at ``setpoint_rate_N_per_s`` (:class:`SetpointShaper`).  A commanded
lift-off moves the set point down to ``liftoff_N`` at the same rate, then the command ramps to the
retract command: the run ends ``DISARMED``.  While the roller is commanded in contact, both forces
below ``loss_N`` for ``loss_periods`` periods is a loss of contact (a web break): ``SAFE``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexmpc._validate import check_int, check_number
from flexmpc.errors import InputError

__all__ = ["EngagementConfig", "Approach", "SetpointShaper", "default_handover_N"]


# A settings class laid out like TareLimits (tare.py): alike in shape, not in content.
@dataclass(frozen=True)
class EngagementConfig:
    """Settings of touchdown, hand-over and lift-off.

    Attributes
    ----------
    approach_rate_V_per_s : float
        Command ramp of an end that has not touched yet, V/s.
    contact_N : float
        Contact is a force above this, N (also the force a touched end holds).
    contact_periods : int
        Periods in a row above ``contact_N`` that make a contact.
    hold_gain_V_per_N_s : float
        Integral gain of the hold of a touched end, V/(N s).
    handover_N : float
        Force both ends are brought to before the controller takes over, N (at least
        ``contact_N``; e.g. the low end of the model's force range).
    handover_tolerance_N : float
        Both ends within this of ``handover_N`` for ``contact_periods`` periods: hand over, N.
    setpoint_rate_N_per_s : float
        Rate of every set-point move of engagement and lift-off, N/s.
    liftoff_N : float
        Force the set point is brought down to before the retract ramp, N; the retract ramp
        begins when both ends have stayed within ``handover_tolerance_N`` of it for
        ``liftoff_hold_periods`` periods in a row (the lift-off is complete), or
        ``liftoff_wait_s`` after the set point got there (a warning: ended by its timeout).
    liftoff_hold_periods : int
        Periods in a row both ends must stay near ``liftoff_N`` (10: a force passing through it
        in an oscillation is not a lift-off).
    liftoff_wait_s : float
        Longest wait for the force to follow the lift-off set point, s.
    loss_N : float
        Both forces below this while in contact: a loss of contact (web break), N.
    loss_periods : int
        Periods in a row below ``loss_N`` that make a loss of contact.
    approach_timeout_s : float
        No hand-over within this time after arming: ``SAFE``, s.
    """

    approach_rate_V_per_s: float = 2.0
    contact_N: float = 1.0
    contact_periods: int = 3
    hold_gain_V_per_N_s: float = 4.0
    handover_N: float = 1.0
    handover_tolerance_N: float = 0.3
    setpoint_rate_N_per_s: float = 10.0
    liftoff_N: float = 1.5
    liftoff_hold_periods: int = 10
    liftoff_wait_s: float = 1.0
    loss_N: float = 0.3
    loss_periods: int = 5
    approach_timeout_s: float = 20.0

    def __post_init__(self) -> None:
        for name in ("approach_rate_V_per_s", "contact_N", "hold_gain_V_per_N_s", "handover_N",
                     "handover_tolerance_N", "setpoint_rate_N_per_s", "liftoff_N", "liftoff_wait_s", "loss_N",
                     "approach_timeout_s"):
            check_number(name, getattr(self, name), 0.0, low_open=True)
        for name in ("contact_periods", "loss_periods", "liftoff_hold_periods"):
            check_int(name, getattr(self, name), 1)
        if not self.loss_N < self.contact_N <= self.handover_N:
            raise InputError(
                f"need loss_N < contact_N <= handover_N, got {self.loss_N}, {self.contact_N}, "
                f"{self.handover_N} N"
            )
        if not self.loss_N < self.liftoff_N:
            raise InputError(f"liftoff_N {self.liftoff_N} must be above loss_N {self.loss_N} N")


class Approach:
    """The touchdown of both ends, one period at a time.

    Parameters
    ----------
    config : EngagementConfig
    period_s : float
    u_start_V : ndarray, shape (2,)
        The command when the approach begins, V.
    t_s : float
        Run time of the start, s.
    """

    def __init__(self, config: EngagementConfig, period_s: float, u_start_V: np.ndarray,
                 t_s: float) -> None:
        self.config = config
        self.period_s = float(period_s)
        self.t_start_s = float(t_s)
        self.u_V = np.asarray(u_start_V, dtype=float).copy()
        self.above = np.zeros(2, dtype=int)
        self.touched = np.zeros(2, dtype=bool)
        self.contact_s = np.full(2, np.nan)
        self.peak_N = np.full(2, -np.inf)
        self.target_N = float(config.contact_N)
        self.near = 0
        self.done = False
        self._all = False

    def step(self, t_s: float, y_N: np.ndarray) -> np.ndarray:
        """The approach command for this period, V, from the reading ``y_N`` (good, (2,), N)."""
        c = self.config
        T = self.period_s
        y = np.asarray(y_N, dtype=float)
        self.above = np.where(y > c.contact_N, self.above + 1, 0)
        new = (~self.touched) & (self.above >= c.contact_periods)
        self.contact_s[new] = t_s
        self.touched |= new
        # overshoot: the force above the hold target, from each end's contact on
        all_now = bool(self.touched.all())
        if all_now and not self._all:  # already pressing harder at arming: start from there
            self.target_N = float(np.clip(y.min(), c.contact_N, c.handover_N))
        self._all = all_now
        self.peak_N = np.where(self.touched, np.maximum(self.peak_N, y - self.target_N),
                               self.peak_N)
        ramp = c.approach_rate_V_per_s * T
        if all_now:
            s = c.setpoint_rate_N_per_s * T
            self.target_N += float(np.clip(c.handover_N - self.target_N, -s, s))
            ok = np.all(np.abs(y - c.handover_N) <= c.handover_tolerance_N)
            at = abs(self.target_N - c.handover_N) < 1e-9
            self.near = self.near + 1 if (ok and at) else 0
            self.done = self.near >= c.contact_periods
        hold = np.clip(c.hold_gain_V_per_N_s * (self.target_N - y) * T, -ramp, ramp)
        self.u_V = self.u_V + np.where(self.touched, hold, ramp)
        return self.u_V.copy()

    @property
    def overshoot_N(self) -> np.ndarray:
        """Largest force of each end above its hold target since its contact, N (nan: no
        contact yet)."""
        return np.where(self.touched, self.peak_N, np.nan)


class SetpointShaper:
    """A set point that moves to a target at a bounded rate, with a preview that does the same.

    Parameters
    ----------
    rate_N_per_s : float
    period_s : float
    start_N : ndarray, shape (2,)
        The set point now, N.
    """

    def __init__(self, rate_N_per_s: float, period_s: float, start_N: np.ndarray) -> None:
        self.step_N = float(rate_N_per_s) * float(period_s)
        self.value_N = np.asarray(start_N, dtype=float).copy()
        self.moved = True

    def shape(self, target_future_N: np.ndarray) -> np.ndarray:
        """Advance one period toward ``target_future_N[0]``; the shaped preview, shape (P, 2), N.

        Row ``i`` of the preview is at most ``(i + 1)`` steps from the current value, so the
        controller sees the ramp it will get.
        """
        r = np.asarray(target_future_N, dtype=float)
        s = self.step_N
        new = self.value_N + np.clip(r[0] - self.value_N, -s, s)
        self.moved = bool(np.any(np.abs(new - self.value_N) > 1e-12))
        self.value_N = new
        i = np.arange(r.shape[0], dtype=float)[:, None]
        return new + np.clip(r - new, -s * i, s * i)

    def reached(self, target_N: np.ndarray, tol_N: float = 1e-9) -> bool:
        """Whether the set point is at ``target_N``."""
        return bool(np.all(np.abs(self.value_N - np.asarray(target_N, dtype=float)) <= tol_N))


def default_handover_N(model=None, *, contact_N: float = 1.0) -> float:
    """The hand-over force for a controller with ``model``: 15 % into the force range the model
    was fitted on (the higher of the two ends' lower bounds), so that the model is used where it
    is valid from the first step; ``contact_N`` without a model, N."""
    sc = getattr(model, "scaler_", None)
    if sc is None:
        return float(contact_N)
    lo = np.asarray(sc.y_min_, dtype=float)
    hi = np.asarray(sc.y_max_, dtype=float)
    return float(max(contact_N, np.max(lo + 0.15 * (hi - lo))))
