"""The HMI's bookkeeping: counts, skipped periods, RMSE since the arm, the control lock."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.hmi.protocol import FIELD, FIELDS, STATES, STATUSES
from flexmpc.hmi.state import ControlLock, RunView
from tests.conftest import examples


def _rec(k, y=(12.0, 12.0), r=(12.0, 12.0), state="RUNNING", status="ok", missed=0.0):
    rec = np.zeros(len(FIELDS))
    rec[FIELD["k"]] = k
    rec[FIELD["time_s"]] = 0.01 * k
    rec[[FIELD["force_inner_N"], FIELD["force_outer_N"]]] = y
    rec[[FIELD["ref_inner_N"], FIELD["ref_outer_N"]]] = r
    rec[FIELD["state"]] = STATES.index(state)
    rec[FIELD["status"]] = STATUSES.index(status) if status else -1
    rec[FIELD["period_ms"]] = 10.0
    rec[FIELD["missed"]] = missed
    rec[FIELD["engaged"]] = float(state in ("RUNNING", "DEGRADED", "FALLBACK"))
    return rec


def test_counts_gaps_and_missed_deadlines():
    v = RunView(history_periods=100)
    ks = [0, 1, 2, 5, 6, 10]
    v.add_records([_rec(k, status="saturated" if k == 5 else "ok", missed=float(k == 6)) for k in ks])
    assert v.periods == 6 and v.skipped == 5 and v.missed == 1
    assert v.status_counts["ok"] == 5 and v.status_counts["saturated"] == 1
    s = v.loop_stats()
    assert s["missed_deadline_share"] == (1 + 5) / 11
    assert s["period_ms"]["p50"] == 10.0
    # solve times only over the periods in which a controller ran
    v = RunView(history_periods=100)
    recs = [_rec(k, status="ok" if k < 3 else None) for k in range(10)]
    for i, r in enumerate(recs):
        r[FIELD["solve_time_us"]] = 40.0 + i if i < 3 else 0.0
    v.add_records(recs)
    assert v.loop_stats()["solve_time_us"]["p50"] == 41.0


@settings(max_examples=examples(40), deadline=None)
@given(st.lists(st.tuples(st.floats(0, 30), st.floats(0, 30)), min_size=1, max_size=50),
       st.integers(0, 20))
def test_rmse_counts_from_the_last_engagement(after, n_before):
    v = RunView(history_periods=200)
    recs = [_rec(k, y=(20.0, 5.0)) for k in range(n_before)]
    recs += [_rec(n_before + k, state="SAFE") for k in range(3)]
    base = n_before + 3
    recs += [_rec(base + k, y=y, r=(12.0, 12.0)) for k, y in enumerate(after)]
    v.add_records(recs)
    y = np.array(after)
    want = np.sqrt(np.mean((y - 12.0) ** 2, axis=0))
    np.testing.assert_allclose(v.rmse_N(), want, atol=1e-4)


def test_history_is_bounded_and_the_csv_names_the_codes():
    v = RunView(history_periods=50)
    v.add_records([_rec(k, state="SAFE" if k % 2 else "RUNNING") for k in range(120)])
    rec = v.recent(1000)
    assert rec.shape == (50, len(FIELDS)) and rec[0, FIELD["k"]] == 70
    lines = v.trace_csv().splitlines()
    assert lines[0].split(",") == list(FIELDS) and len(lines) == 51
    assert lines[-1].split(",")[FIELD["state"]] == "SAFE"


def test_one_holder_at_a_time():
    lock = ControlLock()
    assert lock.take("key-a", "a", "browser a") and lock.take("key-a", "a", "browser a")
    assert not lock.take("key-b", "b", "browser b")
    assert not lock.release("key-b") and lock.holder == "a"
    assert lock.release("key-a") and lock.holder is None
    assert lock.take("key-b", "b", "browser b") and lock.as_dict()["source"] == "browser b"


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_the_lock_binds_the_secret_not_the_public_id():
    """D1: what every page sees (the public id) neither acts nor releases."""
    lock = ControlLock()
    assert lock.take("digest-of-a", "pub-a", "browser pub-a")
    shown = lock.as_dict()
    assert "digest-of-a" not in repr(shown) and shown["holder"] == "pub-a"
    assert not lock.holds(shown["holder"]) and not lock.release(shown["holder"])
    assert not lock.take(shown["holder"], "pub-a", "browser pub-a")
    assert lock.holds("digest-of-a")


def test_the_lock_is_a_lease_that_ends_unseen():
    """D1: the lease ends after lease_s without the holder (a simulated clock)."""
    clock = _Clock()
    lock = ControlLock(lease_s=10.0, clock=clock)
    assert lock.take("ka", "a", "browser a")
    clock.t = 9.9
    assert lock.expire() is None and not lock.take("kb", "b", "browser b")
    lock.seen("ka")  # its live channel is open: the lease starts over
    clock.t = 19.8
    assert lock.expire() is None and lock.holds("ka")  # a request with its secret renews too
    clock.t = 29.81
    assert lock.as_dict()["lease_left_s"] == 0.0
    assert lock.expire() == "browser a" and lock.holder is None
    assert not lock.holds("ka")
    assert lock.take("kb", "b", "browser b")


def test_repeated_events_are_counted_not_kept_again():
    """D7: a request and its answer repeated thousands of times add two events."""
    v = RunView()
    for i in range(2000):
        v.add_event({"kind": "request", "id": i, "action": "retract", "source": "browser x",
                     "detail": {}})
        v.add_event({"kind": "ack", "id": i, "ok": True, "action": "retract", "time_s": i * 0.01,
                     "detail": "DISARMED: ramping to the retract command", "source": "browser x"})
    assert len(v.events) == 2 and v.events[0]["repeats"] == 1999
    v.add_event({"kind": "transition", "from": "DISARMED", "to": "RUNNING", "cause": "armed"})
    v.add_event({"kind": "transition", "from": "RUNNING", "to": "DISARMED", "cause": "retract"})
    v.add_event({"kind": "transition", "from": "DISARMED", "to": "RUNNING", "cause": "armed"})
    assert len(v.events) == 5  # a transition collapses only onto the same one just before
