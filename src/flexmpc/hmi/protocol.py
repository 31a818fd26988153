"""What travels between the control loop and the HMI process: one record per period, events,
operator actions.  One source of truth for the field order and the codes of both sides.
"""

from __future__ import annotations

from flexmpc.runtime.supervisor import State

__all__ = [
    "FIELDS",
    "FIELD",
    "STATES",
    "SOURCES",
    "STATUSES",
    "ACTIONS",
    "ACTION_STATES",
    "action_refusal",
    "LOCKED_ACTIONS",
    "CONFIRMED_ACTIONS",
    "RECORD_SLOTS",
    "EVENT_SLOTS",
    "EVENT_BYTES",
    "INBOX_SLOTS",
    "INBOX_BYTES",
    "code_of",
]

#: The float64 fields of one period's record, in order.
FIELDS: tuple[str, ...] = (
    "k",  # period index
    "time_s",
    "force_inner_N", "force_outer_N",
    "ref_inner_N", "ref_outer_N",
    "u_inner_V", "u_outer_V",
    "state",  # index into STATES
    "source",  # index into SOURCES
    "status",  # index into STATUSES (-1: no controller ran)
    "solve_time_us",
    "period_ms",  # wake-up to wake-up (nan for the first)
    "lateness_ms",
    "compute_ms",
    "missed",  # 1.0 when the command went out after the next deadline
    "engaged",  # 1.0 while the roller is engaged under control (the run's RMSE counts these)
    "wall_time_s",  # the period's wall-clock time (Unix time, s): the page's one time base
    "sp_inner_N", "sp_outer_N",  # the set point the controller follows (nan while retracting)
    "armable",  # 1.0 when the supervisor would accept an arm now (enough good readings)
)
FIELD = {name: i for i, name in enumerate(FIELDS)}

#: The supervisor's states, in the order of its enum (the record holds an index into this).
STATES: tuple[str, ...] = tuple(s.value for s in State)
SOURCES: tuple[str, ...] = ("primary", "hold", "fallback", "retract", "approach")
#: Controller statuses counted by the HMI; any other is counted as ``other``.
STATUSES: tuple[str, ...] = (
    "ok", "extrapolating", "saturated", "max_iter", "nonfinite", "error", "failed", "other",
)

#: Operator actions.  ``retract`` needs neither the control lock nor a confirmation.
ACTIONS: tuple[str, ...] = ("arm", "disarm", "retract", "setpoint")
LOCKED_ACTIONS = frozenset({"arm", "disarm", "setpoint"})
CONFIRMED_ACTIONS = frozenset({"arm", "setpoint"})

#: The supervisor's states in which each operator action means something: the page enables a
#: control only there, and the server and the loop refuse the action elsewhere.
#:
#: * ``arm`` (:meth:`~flexmpc.runtime.supervisor.Supervisor.arm`): from ``DISARMED`` or
#:   ``SAFE`` (touchdown, then the primary), or from ``FALLBACK`` (control back to the primary,
#:   which only an operator gives).  Elsewhere the primary drives already (``RUNNING``), is
#:   recovering by itself (``DEGRADED``) or the roller is being moved (``APPROACH``,
#:   ``LIFTOFF``).
#: * ``disarm`` (the commanded lift-off): while engaged or approaching.  Retracting already
#:   (``DISARMED``, ``SAFE``) or lifting off (``LIFTOFF``: RETRACT ends it at once) it adds
#:   nothing.
#: * ``setpoint``: in every state but ``LIFTOFF`` (whose set point ramps to the lift-off force);
#:   while not engaged it is the set point of the next engagement.
#: * ``retract``: always (one click, no lock: never withheld from the operator).
ACTION_STATES: dict[str, frozenset[str]] = {
    "arm": frozenset({"DISARMED", "SAFE", "FALLBACK"}),
    "disarm": frozenset({"APPROACH", "RUNNING", "DEGRADED", "FALLBACK"}),
    "setpoint": frozenset(STATES) - {"LIFTOFF"},
    "retract": frozenset(STATES),
}


def action_refusal(action: str, state: str | None) -> str:
    """Why ``action`` does not apply in the supervisor state ``state`` (``""``: it applies).

    Parameters
    ----------
    action : str
        One of :data:`ACTIONS`.
    state : str or None
        The supervisor's state; ``None`` (not known yet) refuses nothing: the loop decides.

    Returns
    -------
    str
        The refusal, naming the state and where the action applies; ``""`` when it applies.
    """
    allowed = ACTION_STATES.get(action)
    if allowed is None:
        return f"unknown action {action!r}"
    if state is None or state in allowed:
        return ""
    where = ", ".join(s for s in STATES if s in allowed)
    return f"{action} does not apply while {state}; it applies in {where}"

#: Ring sizes: 8192 periods (82 s at 10 ms) of records; events and actions as JSON text.
RECORD_SLOTS = 8192
EVENT_SLOTS = 512
EVENT_BYTES = 1024
INBOX_SLOTS = 16
INBOX_BYTES = 512


def code_of(table: tuple[str, ...], value: str, default: int = -1) -> int:
    """Index of ``value`` in ``table`` (``default`` when absent)."""
    try:
        return table.index(value)
    except ValueError:
        return default
