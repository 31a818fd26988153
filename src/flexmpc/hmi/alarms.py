"""The operator's alarms, kept as ISA-18.2 asks: priorities, latching, acknowledgement.

Pure bookkeeping (no web, no clock of its own): :class:`AlarmBook` is fed the supervisor's
transitions and the loop's faults (as the HMI's events carry them) and answers which alarms
stand, in which state, and what the banner shows.  The web server (:mod:`flexmpc.hmi.server`)
owns one; see ``docs/hmi.md``.

The alarms:

* **state alarms** ``SAFE``, ``FALLBACK``, ``DEGRADED``: active while the supervisor is in that
  state;
* **fault alarms** ``LOOP_DELAY_MISMATCH``, ``LOOP_DELAY``, ``TRACKING_LOSS``: raised by the
  loop's fault of that kind (the supervisor's ``fault_counts`` key), active until the
  supervisor reaches a state that is not a fault's (``RUNNING``, ``DISARMED``, ``APPROACH``,
  ``LIFTOFF``).

Each alarm is in one of the ISA-18.2 states of :class:`AlarmState`.  Alarms **latch**: one that
returns to normal unacknowledged stays listed (``RTN_UNACK``) until an operator holding the
control lock acknowledges it; one acknowledged while still active stays listed (``ACKED``) until
it returns to normal.  A raised alarm so never leaves the list unacknowledged.  An alarm raised
again before it left the list keeps its one entry and counts the activations (``count``): a
chattering ``DEGRADED`` is one line, not eleven.
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import asdict, dataclass

__all__ = [
    "Priority",
    "AlarmState",
    "AlarmDef",
    "Alarm",
    "AckResult",
    "AlarmBook",
    "STATE_ALARMS",
    "FAULT_ALARMS",
    "FAULT_STATES",
    "ACK_NEEDS_LOCK",
]


class Priority(enum.IntEnum):
    """Alarm priority (1 is the most urgent), as ISA-18.2 ranks by consequence and time to act."""

    HIGH = 1
    MEDIUM = 2
    LOW = 3


class AlarmState(enum.StrEnum):
    """ISA-18.2 alarm states."""

    NORMAL = "NORMAL"  # not active, nothing to acknowledge: not listed
    UNACK = "UNACK"  # active, not acknowledged
    ACKED = "ACKED"  # active, acknowledged
    RTN_UNACK = "RTN_UNACK"  # returned to normal, not acknowledged (latched)


@dataclass(frozen=True)
class AlarmDef:
    """What an alarm is.

    Attributes
    ----------
    tag : str
        Its name on the page (``SAFE``, ``TRACKING_LOSS``, ...).
    priority : Priority
    title : str
        What happened, in words.
    response : str
        What the operator does about it.
    """

    tag: str
    priority: Priority
    title: str
    response: str


#: Alarms of the supervisor's states, by state.
STATE_ALARMS: dict[str, AlarmDef] = {
    "SAFE": AlarmDef(
        "SAFE", Priority.HIGH, "Safe state: the roller retracted after a fault",
        "find the cause in the message, clear it, then arm again"),
    "FALLBACK": AlarmDef(
        "FALLBACK", Priority.MEDIUM, "The fallback controller drives",
        "arm to hand control back to the primary controller, or disarm"),
    "DEGRADED": AlarmDef(
        "DEGRADED", Priority.LOW, "Degraded: the last good command is held",
        "watch: the supervisor recovers or escalates by itself"),
}
#: Alarms of the loop's faults, by the supervisor's ``fault_counts`` key.
FAULT_ALARMS: dict[str, AlarmDef] = {
    "loop_delay_mismatch": AlarmDef(
        "LOOP_DELAY_MISMATCH", Priority.HIGH,
        "Loop delay differs from the model's design delay",
        "identify the model at this loop's delay (the run stopped)"),
    "tracking_loss": AlarmDef(
        "TRACKING_LOSS", Priority.MEDIUM,
        "Tracking loss: the force left its set point (an oscillation, a stuck end)",
        "watch the fallback; re-identify or retune before arming again"),
    "loop_delay": AlarmDef(
        "LOOP_DELAY", Priority.MEDIUM, "Loop delay off its design value",
        "check the machine's link and the load of the loop's computer"),
}
#: The states a fault leads to: a fault alarm stays active while the supervisor is in one.
FAULT_STATES = frozenset({"DEGRADED", "FALLBACK", "SAFE"})
#: The refusal of an acknowledgement by a page without the control lock.
ACK_NEEDS_LOCK = "acknowledging an alarm needs the control lock"

_DEFS: dict[str, AlarmDef] = {d.tag: d for d in (*STATE_ALARMS.values(), *FAULT_ALARMS.values())}


@dataclass
class Alarm:
    """One listed alarm.

    Attributes
    ----------
    tag : str
    priority : int
        :class:`Priority` value.
    title, response : str
    state : AlarmState
    message : str
        The cause of its latest activation (the supervisor's words).
    raised_wall_time : float
        Unix time of its first activation since it was last normal, s.
    last_wall_time : float
        Unix time of its latest activation, s.
    cleared_wall_time : float or None
        Unix time it returned to normal (``None`` while active), s.
    count : int
        Activations since it was last normal.
    acked_by : str
        Who acknowledged it (``""`` until then).
    acked_wall_time : float or None
    """

    tag: str
    priority: int
    title: str
    response: str
    state: AlarmState
    message: str
    raised_wall_time: float
    last_wall_time: float
    cleared_wall_time: float | None = None
    count: int = 1
    acked_by: str = ""
    acked_wall_time: float | None = None

    @property
    def active(self) -> bool:
        """Whether its condition stands."""
        return self.state in (AlarmState.UNACK, AlarmState.ACKED)

    @property
    def unacked(self) -> bool:
        """Whether it waits for an acknowledgement."""
        return self.state in (AlarmState.UNACK, AlarmState.RTN_UNACK)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["state"] = self.state.value
        d["active"], d["unacked"] = self.active, self.unacked
        return d


@dataclass(frozen=True)
class AckResult:
    """The answer to an acknowledgement.

    Attributes
    ----------
    ok : bool
    detail : str
        What was acknowledged, or why nothing was.
    tags : tuple of str
        The alarms acknowledged.
    """

    ok: bool
    detail: str
    tags: tuple[str, ...] = ()


class AlarmBook:
    """The alarms of one run.

    Parameters
    ----------
    journal_size : int
        Journal entries kept (raised, raised again, cleared, acknowledged), oldest dropped.

    Examples
    --------
    >>> book = AlarmBook()
    >>> _ = book.transition("RUNNING", "SAFE", "loss of contact", 100.0)
    >>> _ = book.transition("SAFE", "DISARMED", "operator retract", 101.0)
    >>> [(a.tag, a.state.value) for a in book.listed()]   # latched: still there
    [('SAFE', 'RTN_UNACK')]
    >>> book.acknowledge("SAFE", by="browser 1a2b", wall_time=102.0, has_lock=False).ok
    False
    >>> book.acknowledge("SAFE", by="browser 1a2b", wall_time=102.0, has_lock=True).ok
    True
    >>> book.listed()
    []
    """

    def __init__(self, journal_size: int = 1000) -> None:
        self._alarms: dict[str, Alarm] = {}
        self.journal: deque[dict] = deque(maxlen=int(journal_size))
        self.version = 0  # grows with every change (the page redraws on a new one)

    # --------------------------------------------------------------------------- intake
    def transition(self, from_state: str, to_state: str, cause: str,
                   wall_time: float) -> list[dict]:
        """A supervisor transition: raise the new state's alarm, clear what it ends.

        A note (``from_state == to_state``: an event that leaves the state as it is) changes
        nothing.

        Returns
        -------
        list of dict
            The journal entries it made.
        """
        if from_state == to_state:
            return []
        out: list[dict] = []
        for state, d in STATE_ALARMS.items():
            if state != to_state:
                out += self._clear(d.tag, wall_time)
        if to_state not in FAULT_STATES:
            for d in FAULT_ALARMS.values():
                out += self._clear(d.tag, wall_time)
        if to_state in STATE_ALARMS:
            out += self._raise(STATE_ALARMS[to_state], cause, wall_time)
        return out

    def fault(self, key: str, cause: str, wall_time: float) -> list[dict]:
        """A fault of the loop (a ``fault_counts`` key); keys without an alarm are ignored.

        Returns
        -------
        list of dict
            The journal entries it made.
        """
        d = FAULT_ALARMS.get(key)
        return [] if d is None else self._raise(d, cause, wall_time)

    def acknowledge(self, tag: str | None, *, by: str, wall_time: float,
                    has_lock: bool) -> AckResult:
        """Acknowledge alarm ``tag`` (``None``: every alarm waiting for it).

        Parameters
        ----------
        tag : str or None
        by : str
            Who acknowledges (the page's source), recorded.
        wall_time : float
            Unix time, s.
        has_lock : bool
            Whether ``by`` holds the control lock; without it nothing is acknowledged.

        Returns
        -------
        AckResult
        """
        if not has_lock:
            return AckResult(False, ACK_NEEDS_LOCK)
        if tag is not None and tag not in _DEFS:
            return AckResult(False, f"no alarm is called {tag!r}; the alarms are "
                                    f"{', '.join(_DEFS)}")
        waiting = [a for a in self.listed() if a.unacked and (tag is None or a.tag == tag)]
        if not waiting:
            return AckResult(False, "no alarm waits for an acknowledgement" if tag is None
                             else f"alarm {tag} does not wait for an acknowledgement")
        for a in waiting:
            a.acked_by, a.acked_wall_time = by, float(wall_time)
            if a.state is AlarmState.UNACK:
                a.state = AlarmState.ACKED
            else:
                del self._alarms[a.tag]
            self._journal("acknowledged", a, wall_time, by=by)
        tags = tuple(a.tag for a in waiting)
        return AckResult(True, f"acknowledged {', '.join(tags)}", tags)

    # -------------------------------------------------------------------------- answers
    def get(self, tag: str) -> Alarm | None:
        """The listed alarm ``tag`` (``None``: normal)."""
        return self._alarms.get(tag)

    def listed(self) -> list[Alarm]:
        """The alarms not normal, in the order of the page: waiting for an acknowledgement
        first, then by priority, then the latest activation first."""
        return sorted(self._alarms.values(),
                      key=lambda a: (not a.unacked, a.priority, -a.last_wall_time, a.tag))

    def top(self) -> Alarm | None:
        """The alarm the banner shows (the first listed), ``None`` when none is listed."""
        listed = self.listed()
        return listed[0] if listed else None

    def as_dict(self) -> dict:
        """What every page shows: the listed alarms, how many wait, the banner's."""
        listed = self.listed()
        return {"version": self.version, "alarms": [a.as_dict() for a in listed],
                "unacked": sum(a.unacked for a in listed),
                "top": listed[0].tag if listed else None}

    # -------------------------------------------------------------------------- changes
    def _raise(self, d: AlarmDef, cause: str, wall_time: float) -> list[dict]:
        a = self._alarms.get(d.tag)
        if a is None:
            a = Alarm(d.tag, int(d.priority), d.title, d.response, AlarmState.UNACK, str(cause),
                      float(wall_time), float(wall_time))
            self._alarms[d.tag] = a
            return [self._journal("raised", a, wall_time)]
        a.state = AlarmState.UNACK  # a new activation needs a new acknowledgement
        a.count += 1
        a.message, a.last_wall_time, a.cleared_wall_time = str(cause), float(wall_time), None
        a.acked_by, a.acked_wall_time = "", None
        return [self._journal("raised again", a, wall_time)]

    def _clear(self, tag: str, wall_time: float) -> list[dict]:
        a = self._alarms.get(tag)
        if a is None or not a.active:
            return []
        if a.state is AlarmState.ACKED:
            del self._alarms[tag]
        else:
            a.state = AlarmState.RTN_UNACK
        a.cleared_wall_time = float(wall_time)
        return [self._journal("cleared", a, wall_time)]

    def _journal(self, what: str, a: Alarm, wall_time: float, by: str = "") -> dict:
        self.version += 1
        entry = {"kind": "alarm", "what": what, "tag": a.tag, "priority": a.priority,
                 "state": a.state.value if a.tag in self._alarms else AlarmState.NORMAL.value,
                 "message": a.message, "count": a.count, "wall_time": float(wall_time)}
        if by:
            entry["source"] = by
        self.journal.append(entry)
        return entry
