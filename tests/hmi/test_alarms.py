"""The alarm book: ISA-18.2 states, latching, acknowledgement only with the control lock, the
banner's choice; rules that hold for every sequence of transitions, faults and acknowledgements
(hypothesis)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.hmi.alarms import (
    ACK_NEEDS_LOCK,
    FAULT_ALARMS,
    FAULT_STATES,
    STATE_ALARMS,
    AlarmBook,
    AlarmState,
    Priority,
)
from flexmpc.hmi.protocol import STATES
from tests.conftest import examples

TAGS = [d.tag for d in (*STATE_ALARMS.values(), *FAULT_ALARMS.values())]
OP = "browser 0a1b2c3d at 127.0.0.1"


def _states(book):
    return {a.tag: a.state for a in book.listed()}


def test_a_state_alarm_is_active_while_in_its_state_then_latches():
    book = AlarmBook()
    book.transition("RUNNING", "DEGRADED", "measurement: nan", 1.0)
    assert _states(book) == {"DEGRADED": AlarmState.UNACK}
    book.transition("DEGRADED", "RUNNING", "recovered after 10 good periods", 2.0)
    assert _states(book) == {"DEGRADED": AlarmState.RTN_UNACK}  # latched, not gone
    assert book.get("DEGRADED").cleared_wall_time == 2.0
    assert book.acknowledge("DEGRADED", by=OP, wall_time=3.0, has_lock=True).ok
    assert _states(book) == {}


def test_acknowledged_while_active_it_stays_listed_until_it_clears():
    book = AlarmBook()
    book.transition("RUNNING", "SAFE", "loss of contact (web break?)", 1.0)
    res = book.acknowledge(None, by=OP, wall_time=2.0, has_lock=True)
    assert res.ok and res.tags == ("SAFE",)
    a = book.get("SAFE")
    assert a.state is AlarmState.ACKED and a.acked_by == OP and a.acked_wall_time == 2.0
    book.transition("SAFE", "SAFE", "reconnected", 3.0)  # a note: the state stays
    assert book.get("SAFE").state is AlarmState.ACKED
    book.transition("SAFE", "APPROACH", "operator armed", 4.0)
    assert book.listed() == []


def test_acknowledging_needs_the_lock_and_changes_nothing_without_it():
    book = AlarmBook()
    book.transition("RUNNING", "FALLBACK", "tracking loss", 1.0)
    before = book.as_dict()
    res = book.acknowledge(None, by=OP, wall_time=2.0, has_lock=False)
    assert not res.ok and res.detail == ACK_NEEDS_LOCK and res.tags == ()
    assert book.as_dict() == before


def test_refusals_name_what_is_wrong():
    book = AlarmBook()
    res = book.acknowledge("SAFE", by=OP, wall_time=1.0, has_lock=True)
    assert not res.ok and "SAFE does not wait" in res.detail
    res = book.acknowledge("FIRE", by=OP, wall_time=1.0, has_lock=True)
    assert not res.ok and "'FIRE'" in res.detail and "SAFE" in res.detail
    assert not book.acknowledge(None, by=OP, wall_time=1.0, has_lock=True).ok


def test_a_fault_alarm_stays_active_while_the_fault_state_lasts():
    book = AlarmBook()
    cause = "loop delay: 14 of the last 100 periods off the design delay of 2 period(s)"
    book.fault("loop_delay", cause, 1.0)
    book.transition("RUNNING", "DEGRADED", cause, 1.0)
    book.transition("DEGRADED", "FALLBACK", cause, 1.0)
    a = book.get("LOOP_DELAY")
    assert a.active and a.message == cause and a.priority == Priority.MEDIUM
    book.transition("FALLBACK", "SAFE", "the fallback did not help", 5.0)
    assert book.get("LOOP_DELAY").active  # SAFE is still the fault's state
    book.transition("SAFE", "DISARMED", "operator retract", 6.0)
    assert book.get("LOOP_DELAY").state is AlarmState.RTN_UNACK
    assert book.get("SAFE").state is AlarmState.RTN_UNACK
    assert book.get("DEGRADED").state is AlarmState.RTN_UNACK


def test_faults_without_an_alarm_are_ignored():
    book = AlarmBook()
    assert book.fault("nan", "measurement: nan", 1.0) == []
    assert book.listed() == []


def test_a_chattering_alarm_is_one_entry_that_counts():
    book = AlarmBook()
    for i in range(11):
        book.transition("RUNNING", "DEGRADED", f"deadline overrun {i}", 10.0 + i)
        book.transition("DEGRADED", "RUNNING", "recovered", 10.5 + i)
    (a,) = book.listed()
    assert a.tag == "DEGRADED" and a.count == 11 and a.message == "deadline overrun 10"
    assert a.raised_wall_time == 10.0 and a.last_wall_time == 20.0
    assert [e["what"] for e in book.journal][:3] == ["raised", "cleared", "raised again"]


def test_raised_again_after_an_acknowledgement_needs_a_new_one():
    book = AlarmBook()
    book.fault("tracking_loss", "RMS error 0.8 / 0.2 N", 1.0)
    book.acknowledge("TRACKING_LOSS", by=OP, wall_time=2.0, has_lock=True)
    book.fault("tracking_loss", "RMS error 0.9 / 0.2 N", 3.0)
    a = book.get("TRACKING_LOSS")
    assert a.state is AlarmState.UNACK and a.acked_by == "" and a.count == 2


def test_the_banner_shows_the_unacknowledged_first_then_the_most_urgent():
    book = AlarmBook()
    book.transition("RUNNING", "DEGRADED", "controller: overrun", 1.0)
    assert book.top().tag == "DEGRADED"
    book.transition("DEGRADED", "FALLBACK", "controller: overrun", 1.1)
    assert book.top().tag == "FALLBACK"  # MEDIUM before LOW
    book.transition("FALLBACK", "SAFE", "the fallback did not help", 2.0)
    assert book.top().tag == "SAFE"  # HIGH first
    book.acknowledge("SAFE", by=OP, wall_time=3.0, has_lock=True)
    assert book.top().tag == "FALLBACK"  # the acknowledged one goes behind those waiting
    book.acknowledge(None, by=OP, wall_time=4.0, has_lock=True)
    assert book.top().tag == "SAFE" and book.as_dict()["unacked"] == 0  # only SAFE still active
    assert [a.tag for a in book.listed()] == ["SAFE"]


# ------------------------------------------------------------------------------ properties
_op = st.one_of(
    st.tuples(st.just("transition"), st.sampled_from(STATES), st.sampled_from(STATES)),
    st.tuples(st.just("fault"), st.sampled_from([*FAULT_ALARMS, "nan", "controller", "machine"])),
    st.tuples(st.just("ack"), st.one_of(st.none(), st.sampled_from(TAGS)), st.booleans()),
)


def _replay(ops):
    """Apply ``ops`` to a fresh book, checking the invariants after each; the book."""
    book = AlarmBook()
    need_ack: set[str] = set()  # raised and not acknowledged by a lock holder since
    state = None
    for i, op in enumerate(ops):
        t = float(i)
        before = book.as_dict()
        if op[0] == "transition":
            _, frm, to = op
            book.transition(frm, to, f"cause {i}", t)
            if frm != to:
                state = to
                if to in STATE_ALARMS:
                    need_ack.add(to)
        elif op[0] == "fault":
            book.fault(op[1], f"fault {i}", t)
            if op[1] in FAULT_ALARMS:
                need_ack.add(FAULT_ALARMS[op[1]].tag)
        else:
            _, tag, lock = op
            res = book.acknowledge(tag, by=OP, wall_time=t, has_lock=lock)
            if not lock:
                assert not res.ok and book.as_dict() == before  # refused: nothing changed
            need_ack -= set(res.tags)
            if res.ok:
                assert all(tag is None or x == tag for x in res.tags)
        listed = {a.tag: a for a in book.listed()}
        # latching: an alarm never leaves the list (nor the waiting) unacknowledged
        for tag in need_ack:
            assert tag in listed and listed[tag].unacked, (tag, op)
        for a in listed.values():
            assert a.unacked == (a.tag in need_ack)
            assert a.count >= 1
        # a state alarm is active exactly while the supervisor is in its state
        for s, d in STATE_ALARMS.items():
            active = d.tag in listed and listed[d.tag].active
            assert active == (state == s), (s, state, op)
        # a transition out of the fault states ends every fault alarm's condition
        if op[0] == "transition" and op[1] != op[2] and state not in FAULT_STATES:
            assert not any(listed[d.tag].active for d in FAULT_ALARMS.values() if d.tag in listed)
        top = book.top()
        if top is not None:
            assert (not top.unacked, top.priority) == min((not a.unacked, a.priority)
                                                          for a in listed.values())
    return book


@settings(max_examples=examples(300), deadline=None)
@given(st.lists(_op, max_size=60))
def test_every_sequence_keeps_the_alarm_rules(ops):
    _replay(ops)


@settings(max_examples=examples(200), deadline=None)
@given(st.lists(_op, max_size=40))
def test_after_acknowledging_all_only_active_alarms_remain(ops):
    book = _replay(ops)
    book.acknowledge(None, by=OP, wall_time=1e6, has_lock=True)
    assert all(a.state is AlarmState.ACKED for a in book.listed())
    assert book.as_dict()["unacked"] == 0


@settings(max_examples=examples(200), deadline=None)
@given(st.lists(_op, max_size=40), st.one_of(st.none(), st.sampled_from(TAGS)))
def test_without_the_lock_nothing_is_ever_acknowledged(ops, tag):
    book = AlarmBook()
    for i, op in enumerate(ops):
        if op[0] == "transition":
            book.transition(op[1], op[2], "c", float(i))
        elif op[0] == "fault":
            book.fault(op[1], "f", float(i))
        res = book.acknowledge(tag, by=OP, wall_time=float(i), has_lock=False)
        assert not res.ok and res.detail == ACK_NEEDS_LOCK
    assert not any(e["what"] == "acknowledged" for e in book.journal)


@pytest.mark.parametrize("tag", TAGS)
def test_every_alarm_has_a_priority_title_and_response(tag):
    d = {x.tag: x for x in (*STATE_ALARMS.values(), *FAULT_ALARMS.values())}[tag]
    assert d.priority in set(Priority) and d.title and d.response
