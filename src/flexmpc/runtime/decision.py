"""What the supervisor decides each period, its states' transition table and the engagement
record: the types the runner, the run log, the HMI link and the run's figures consume.

:meth:`flexmpc.runtime.supervisor.Supervisor.step` returns a :class:`PeriodDecision`, the way a
PLC function block returns its outputs: the consumers read the decision, not the supervisor's
attributes, and the transitions since the last decision come with it (one cursor, the
supervisor's).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from flexmpc.control.protocol import ControllerInfo

__all__ = ["State", "Transition", "TRANSITIONS", "ENGAGED_STATES", "PeriodDecision",
           "EngagementRecord"]


class State(enum.StrEnum):
    """Supervisor states."""
    RUNNING = "RUNNING"
    DEGRADED = "DEGRADED"
    FALLBACK = "FALLBACK"
    SAFE = "SAFE"
    DISARMED = "DISARMED"
    APPROACH = "APPROACH"
    LIFTOFF = "LIFTOFF"


#: Every state change the supervisor may make: state -> the states it may go to. SAFE is
#: reachable from every state (a fault); only arming leaves SAFE and DISARMED. A change to the
#: same state is a re-arming (RUNNING, APPROACH) or a refused start (SAFE).
TRANSITIONS: Mapping[State, frozenset[State]] = MappingProxyType({
    State.SAFE: frozenset({State.RUNNING, State.APPROACH, State.DISARMED, State.SAFE}),
    State.DISARMED: frozenset({State.RUNNING, State.APPROACH, State.SAFE}),
    State.APPROACH: frozenset({State.RUNNING, State.APPROACH, State.SAFE, State.DISARMED}),
    State.RUNNING: frozenset({State.RUNNING, State.DEGRADED, State.LIFTOFF, State.SAFE,
                              State.DISARMED}),
    State.DEGRADED: frozenset({State.RUNNING, State.FALLBACK, State.LIFTOFF, State.SAFE,
                               State.DISARMED}),
    State.FALLBACK: frozenset({State.RUNNING, State.LIFTOFF, State.SAFE, State.DISARMED}),
    State.LIFTOFF: frozenset({State.RUNNING, State.DISARMED, State.SAFE}),
})

#: States in which a period counts as engaged (once the set point has reached the reference).
ENGAGED_STATES = frozenset({State.RUNNING, State.DEGRADED, State.FALLBACK})


@dataclass(frozen=True)
class Transition:
    """One state change (``from_state == to_state``: a note, the state unchanged).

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


@dataclass(frozen=True, slots=True)
class PeriodDecision:
    """One period's decision.

    Attributes
    ----------
    command_V : ndarray, shape (2,)
        The command to send, V: finite, within the limits and the rate limit.
    state : State
        The state after the period.
    source : str
        What chose the command: ``primary``, ``fallback``, ``hold``, ``approach`` or
        ``retract``.
    fault : str
        The period's fault (``measurement: ...`` for a refused reading); ``""`` when none.
    setpoint_N : ndarray, shape (2,)
        The set point the controller was given, N (NaN where none: approach, retract).
    info : ControllerInfo or None
        The driving controller's report of the period; None when no controller was stepped.
    solve_time_s : float
        Time the controller's step took, s (0 when none was stepped).
    transitions : tuple of Transition
        The transitions since the last decision (those of arming or a stop between periods
        included), in order.
    engaged : bool
        Whether the period counts as engaged: a controller drives and the set point has
        reached the reference (RUNNING, without engagement settings).
    """

    command_V: np.ndarray
    state: State
    source: str
    fault: str
    setpoint_N: np.ndarray
    info: ControllerInfo | None
    solve_time_s: float
    transitions: tuple[Transition, ...]
    engaged: bool

    @property
    def rejected(self) -> bool:
        """Whether the supervisor refused the period's reading (left out of the figures)."""
        return self.fault.startswith("measurement:")


def _floats(v) -> list[float | None]:
    return [None if math.isnan(x) else float(x) for x in v]


@dataclass(slots=True)
class EngagementRecord:
    """The engagement of one arming: touchdown, hand-over, the set point reaching the reference.

    Times are run times, s; ``None`` until they happen.

    Attributes
    ----------
    armed_s : float
    contact_s : list of float or None, or None
        Touchdown of each end.
    touchdown_overshoot_N : list of float or None, or None
    model_fit : dict or None
        The model's one-step fit on the first contact data (with a fit check).
    handover_s : float or None
    handover_force_N : list of float or None
    engaged_s : float or None
        When the shaped set point reached the reference.
    """

    armed_s: float
    contact_s: list | None = None
    touchdown_overshoot_N: list | None = None
    model_fit: dict | None = None
    handover_s: float | None = None
    handover_force_N: list | None = None
    engaged_s: float | None = None

    def touchdown(self, contact_s, overshoot_N) -> None:
        """The approach's touchdown times and overshoots so far (NaN: not yet)."""
        self.contact_s = _floats(contact_s)
        self.touchdown_overshoot_N = _floats(overshoot_N)

    @property
    def engaged(self) -> bool:
        """Whether the set point has reached the reference since this arming."""
        return self.engaged_s is not None

    @property
    def engagement_time_s(self) -> float | None:
        """From arming to engagement, s."""
        return None if self.engaged_s is None else self.engaged_s - self.armed_s

    def to_dict(self) -> dict:
        """The run JSON's ``engagement`` (the keys that happened, in the order they do)."""
        out: dict = {"armed_s": self.armed_s}
        for key in ("contact_s", "touchdown_overshoot_N", "model_fit", "handover_s",
                    "handover_force_N", "engaged_s"):
            v = getattr(self, key)
            if v is not None:
                out[key] = v
        if self.engaged_s is not None:
            out["engagement_time_s"] = self.engagement_time_s
        return out
