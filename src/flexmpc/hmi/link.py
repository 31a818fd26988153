"""The control loop's side of the HMI: publish one record per period, take operator actions.

:class:`HmiLink` is handed to :class:`~flexmpc.runtime.runner.Runner` as ``telemetry``.  Once per
period, after the command went out, the runner calls :meth:`HmiLink.period`, which writes a
fixed-size record into a shared-memory ring (never blocks: the oldest record is overwritten),
publishes new supervisor transitions as events, and takes at most one pending operator action
from the inbox.  Actions act in the loop's own thread, between two periods; they change the
command of the next period at the earliest.  The web server runs in another process
(:mod:`flexmpc.hmi.process`) and reads the rings at its own pace.
"""

from __future__ import annotations

import json
import logging
import math
import time

import numpy as np

from flexmpc.hmi.alarms import FAULT_ALARMS
from flexmpc.hmi.protocol import (
    EVENT_BYTES,
    EVENT_SLOTS,
    FIELDS,
    INBOX_BYTES,
    INBOX_SLOTS,
    RECORD_SLOTS,
    SOURCES,
    STATES,
    STATUSES,
    action_refusal,
    code_of,
)
from flexmpc.hmi.ring import SlotRing

__all__ = ["HmiLink"]

_log = logging.getLogger("flexmpc.hmi")


class HmiLink:
    """Telemetry out, operator actions in, for one run.

    Parameters
    ----------
    setpoint_range_N : tuple of float
        Allowed set points ``(low, high)``, N, both cells (checked here again, after the server).
    """

    def __init__(self, setpoint_range_N: tuple[float, float]) -> None:
        self.setpoint_range_N = (float(setpoint_range_N[0]), float(setpoint_range_N[1]))
        self.records = SlotRing(RECORD_SLOTS, 8 * len(FIELDS))
        self.events = SlotRing(EVENT_SLOTS, EVENT_BYTES)
        self.inbox = SlotRing(INBOX_SLOTS, INBOX_BYTES)
        self._rec = np.zeros(len(FIELDS))
        self._faults: dict[str, int] = {}
        self.actions_applied = 0
        self.noops_unrecorded = 0
        self._noop: tuple[str, int] | None = None

    @property
    def names(self) -> dict[str, str]:
        """Names of the three rings, for the HMI process to attach to."""
        return {"records": self.records.name, "events": self.events.name, "inbox": self.inbox.name}

    # ------------------------------------------------------------------ called by the loop
    def period(self, runner, k, t_run, y, decision, r, wake, prev_wake, deadline, done,
               missed) -> None:
        """Publish period ``k`` and apply at most one pending operator action.

        Parameters
        ----------
        runner : Runner
        k : int
            Period index.
        t_run : float
            Run time, s.
        y, r : ndarray, shape (2,)
            Measurement N and reference N of the period.
        decision : PeriodDecision
            The supervisor's decision of the period (command, state, source, fault, set point,
            the controller's report, the new transitions, engaged).
        wake, prev_wake, deadline, done : float or None
            Clock readings of the period, s.
        missed : bool
        """
        sup = runner.supervisor
        rec = self._rec
        yy = np.asarray(y, dtype=float).reshape(-1)
        info, u = decision.info, decision.command_V
        rec[0] = k
        rec[1] = t_run
        rec[2], rec[3] = yy[0], yy[1]
        rec[4], rec[5] = r[0], r[1]
        rec[6], rec[7] = u[0], u[1]
        rec[8] = code_of(STATES, decision.state.value)
        rec[9] = code_of(SOURCES, decision.source)
        rec[10] = -1 if info is None else code_of(STATUSES, info.status, len(STATUSES) - 1)
        rec[11] = decision.solve_time_s * 1e6
        rec[12] = (wake - prev_wake) * 1e3 if prev_wake is not None else math.nan
        rec[13] = (wake - deadline) * 1e3
        rec[14] = (done - wake) * 1e3
        rec[15] = 1.0 if missed else 0.0
        rec[16] = 1.0 if decision.engaged else 0.0
        rec[17] = wall = time.time()
        sp = decision.setpoint_N
        rec[18], rec[19] = sp[0], sp[1]
        rec[20] = 0.0 if sup.arm_blocker else 1.0
        self.records.write_floats(rec)
        if sup.fault_counts != self._faults:  # a new fault of the period: before its transitions
            for key, n in sup.fault_counts.items():
                if key in FAULT_ALARMS and n != self._faults.get(key, 0):
                    self._event({"kind": "fault", "fault": key, "time_s": t_run,
                                 "wall_time": wall, "cause": decision.fault})
            self._faults = dict(sup.fault_counts)
        for tr in decision.transitions:
            self._event({
                "kind": "transition", "time_s": tr.time_s, "from": tr.from_state.value,
                "to": tr.to_state.value, "cause": tr.cause,
                "wall_time": wall - (t_run - tr.time_s),
            })
        if self.inbox.written != self.inbox.read_count:
            for raw in self.inbox.read_bytes(limit=1):
                self._apply(runner, t_run, raw)

    def close(self) -> None:
        """Tell the HMI the run has ended; keep the memory until :meth:`unlink`."""
        self.records.close_writer()
        self.events.close_writer()

    def unlink(self) -> None:
        """Free the shared memory."""
        for ring in (self.records, self.events, self.inbox):
            ring.close()
            ring.unlink()

    # ----------------------------------------------------------------------------- actions
    def _event(self, event: dict) -> None:
        data = json.dumps(event, allow_nan=False, default=str).encode()
        if len(data) > EVENT_BYTES:
            event = dict(event)
            event["cause"] = str(event.get("cause", ""))[:200] + " ..."
            event.pop("detail", None)
            data = json.dumps(event, allow_nan=False, default=str).encode()[:EVENT_BYTES]
        self.events.write_bytes(data)

    def _apply(self, runner, t_run: float, raw: bytes) -> None:
        try:
            act = json.loads(raw.decode())
            name = str(act["action"])
            source = str(act.get("source", "hmi"))[:120]
            aid = int(act.get("id", 0))
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            self._event({"kind": "ack", "id": 0, "ok": False, "action": "?", "time_s": t_run,
                         "detail": "malformed action", "source": "hmi"})
            return
        ok, detail = self._act(runner, t_run, name, act, source)
        self.actions_applied += 1
        _log.log(logging.INFO if ok else logging.WARNING, "%.3f s: %s by %s: %s",
                 t_run, name, source, detail)
        self._event({"kind": "ack", "id": aid, "ok": ok, "action": name, "time_s": t_run,
                     "detail": detail, "source": source, "wall_time": time.time()})

    def _note_once(self, sup, t_run: float, what: str, cause: str) -> None:
        """Record a no-op request (``what``) in the supervisor's transitions once, not once per
        request: the same no-op again, with no transition since, is only counted
        (``noops_unrecorded``)."""
        if self._noop == (what, len(sup.transitions)):
            self.noops_unrecorded += 1
            return
        sup.note(t_run, cause)
        self._noop = (what, len(sup.transitions))

    def _act(self, runner, t_run: float, name: str, act: dict, source: str) -> tuple[bool, str]:
        sup = runner.supervisor
        if getattr(runner, "stopping", False) and name != "retract":
            return False, "refused: the run is stopping"
        refusal = action_refusal(name, sup.state.value)
        if refusal:
            return False, refusal
        if name == "arm":
            if sup.arm(t_run, f"operator armed ({source})"):
                return True, f"armed: {sup.state.value}"
            return False, f"arm refused: {sup.arm_refusal}"
        if name == "retract":  # at once: the ramp to the retract command
            if sup.state.value in ("SAFE", "DISARMED"):
                self._note_once(sup, t_run, f"retract {sup.state.value}",
                                f"operator retract ({source}); already {sup.state.value}")
            else:
                sup.disarm(t_run, f"operator retract ({source})", fault=False)
            return True, f"{sup.state.value}: ramping to the retract command"
        if name == "disarm":  # a commanded lift-off (set point ramps down first, if configured)
            if sup.lift_off(t_run, f"operator disarmed ({source})"):
                return True, f"{sup.state.value}: lifting off"
            return True, f"{sup.state.value}: ramping to the retract command"
        if name == "setpoint":
            lo, hi = self.setpoint_range_N
            sp = (_number(act.get("inner_N")), _number(act.get("outer_N")))
            if None in sp:
                return False, "set point needs inner_N and outer_N as JSON numbers"
            if not all(math.isfinite(v) and lo <= v <= hi for v in sp):
                return False, f"set point {sp} N outside [{lo}, {hi}] N"
            # lazy: references load only when the operator sets a set point
            from flexmpc.sim.references import ConstantReference

            runner.reference = ConstantReference(level_N=sp, duration_s=1e12)
            sup.note(t_run, f"operator set point {sp[0]:g} / {sp[1]:g} N ({source})")
            return True, f"set point {sp[0]:g} / {sp[1]:g} N"
        return False, f"unknown action {name!r}"


def _number(value) -> float | None:
    """A JSON number as a float; ``None`` for a string, a boolean or anything else."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        return float(value)
    except OverflowError:
        return math.inf
