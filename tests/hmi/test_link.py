"""The loop's side of the HMI: one record per period, transitions as events, operator actions
applied between periods (simulated time, the runtime tests' harness)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexmpc.hmi.link import HmiLink
from flexmpc.hmi.protocol import FIELD, STATES
from flexmpc.hmi.ring import SlotRing
from tests.runtime.conftest import PI, Harness


@pytest.fixture
def link():
    lk = HmiLink((5.0, 20.0))
    yield lk
    lk.unlink()


def _run(link, duration_s, actions=()):
    """Run the PI on the twin with ``link``; ``actions`` = [(time_s, dict)] sent to its inbox."""
    h = Harness(primary=PI())
    inbox = SlotRing(name=link.inbox.name)
    todo = sorted(actions, key=lambda a: a[0])

    def on_period(runner, t_s):
        while todo and todo[0][0] <= t_s + 1e-9:
            inbox.write_bytes(json.dumps(todo.pop(0)[1]).encode())

    h.runner.telemetry = link
    h.runner.on_period = on_period
    res = h.run(duration_s)
    inbox.close()
    return h, res


def _events(link):
    reader = SlotRing(name=link.events.name)
    out = [json.loads(b) for b in reader.read_bytes()]
    reader.close()
    return out


def test_every_period_is_published_as_the_loop_saw_it(link):
    _, res = _run(link, 2.0)
    reader = SlotRing(name=link.records.name)
    recs = np.array(reader.read_floats())
    reader.close()
    n = len(res.time_s)
    assert recs.shape == (n, len(FIELD)) and reader.lost == 0
    np.testing.assert_array_equal(recs[:, FIELD["k"]], np.arange(n))
    np.testing.assert_array_equal(recs[:, FIELD["time_s"]], res.time_s)
    np.testing.assert_array_equal(recs[:, [FIELD["force_inner_N"], FIELD["force_outer_N"]]], res.y_N)
    np.testing.assert_array_equal(recs[:, [FIELD["u_inner_V"], FIELD["u_outer_V"]]], res.u_V)
    np.testing.assert_array_equal(recs[:, [FIELD["ref_inner_N"], FIELD["ref_outer_N"]]], res.reference_N)
    assert [STATES[int(s)] for s in recs[:, FIELD["state"]]] == list(res.states)
    ev = _events(link)
    assert ev[0]["kind"] == "transition" and ev[0]["to"] == "RUNNING"


def test_operator_actions_act_between_periods_and_are_acknowledged(link):
    src = "browser 01ab at 127.0.0.1"
    acts = [
        (0.5, {"id": 1, "action": "retract", "source": src}),
        (1.0, {"id": 2, "action": "arm", "source": src}),
        (1.5, {"id": 3, "action": "setpoint", "source": src, "inner_N": 14.0, "outer_N": 13.0}),
        (1.6, {"id": 4, "action": "setpoint", "source": src, "inner_N": 40.0, "outer_N": 13.0}),
        (1.7, {"id": 5, "action": "setpoint", "source": src, "inner_N": float("nan"), "outer_N": 1}),
        (1.8, {"id": 6, "action": "launch", "source": src}),
        (1.9, {"id": 7, "action": "disarm", "source": src}),
    ]
    h, res = _run(link, 2.5, acts)
    t, s = res.time_s, np.array(res.states)
    assert set(s[(t > 0.52) & (t < 1.0)]) == {"DISARMED"}  # a commanded stop, not a fault
    assert set(s[(t > 1.02) & (t < 1.9)]) == {"RUNNING"}
    assert set(s[t > 1.92]) == {"DISARMED"}
    r = res.reference_N
    np.testing.assert_array_equal(r[t < 1.5], np.full((np.sum(t < 1.5), 2), 12.0))
    np.testing.assert_array_equal(r[(t > 1.52)][0], [14.0, 13.0])
    acks = {e["id"]: e for e in _events(link) if e["kind"] == "ack"}
    assert [acks[i]["ok"] for i in range(1, 8)] == [True, True, True, False, False, False, True]
    assert "outside [5.0, 20.0]" in acks[4]["detail"] and "unknown action" in acks[6]["detail"]
    assert all(a["source"] == src for a in acks.values())
    causes = [tr.cause for tr in res.transitions]
    assert f"operator retract ({src})" in causes and f"operator armed ({src})" in causes
    assert f"operator set point 14 / 13 N ({src})" in causes
    assert f"operator disarmed ({src})" in causes


def test_a_reader_that_never_reads_costs_the_loop_nothing_but_old_records(link):
    _, res = _run(link, 100.0)  # 10 000 periods into an 8192-slot ring nobody reads
    n = res.summary["periods"]  # the 10 000 and the lift-off's
    assert n >= 10_000
    reader = SlotRing(name=link.records.name)
    recs = reader.read_floats()
    assert len(recs) == link.records.slots and reader.lost == n - link.records.slots
    ks = np.array([r[FIELD["k"]] for r in recs])
    assert np.all(np.diff(ks) == 1) and ks[-1] >= 9_999  # the newest ones, in order
    reader.close()


class _OffsetPI(PI):
    """The tests' PI; from ``at_s`` on its command is off by 1.5 V on the inner end."""

    def __init__(self, at_s: float) -> None:
        super().__init__()
        self.at_s, self.t = at_s, 0.0

    def step(self, y, r):
        self.t += self.dt
        u = super().step(y, r)
        return u + (np.array([1.5, 0.0]) if self.t >= self.at_s else 0.0)


def test_a_fault_is_published_before_its_transitions_all_on_the_wall_clock(link):
    h = Harness(primary=_OffsetPI(at_s=1.0), fallback=PI())
    h.runner.telemetry = link
    res = h.run(4.0)
    ev = _events(link)
    kinds = [(e["kind"], e.get("fault") or e.get("to")) for e in ev]
    at = [i for i, k in enumerate(kinds) if k == ("fault", "tracking_loss")]
    assert len(at) == res.summary["fault_counts"]["tracking_loss"] == 2  # each one, once
    assert kinds[at[0] + 1: at[0] + 3] == [("transition", "DEGRADED"), ("transition", "FALLBACK")]
    assert kinds[at[1] + 1] == ("transition", "SAFE")  # the slow PI fallback did not help
    assert all(ev[i]["cause"].startswith("tracking loss: RMS error") for i in at)
    # one time base: every event carries its wall time, in order with the records'
    walls = [e["wall_time"] for e in ev]
    assert walls == sorted(walls) and walls[0] > 1e9
    reader = SlotRing(name=link.records.name)
    recs = np.array(reader.read_floats())
    reader.close()
    w = recs[:, FIELD["wall_time_s"]]
    assert np.all(np.diff(w) >= 0) and w[0] - 1.0 <= walls[0] <= w[-1] + 1.0
    # the set point the controller follows, nan while retracting; whether arming would be taken
    states = [STATES[int(s)] for s in recs[:, FIELD["state"]]]
    sp = recs[:, [FIELD["sp_inner_N"], FIELD["sp_outer_N"]]]
    running = np.array([s == "RUNNING" for s in states])
    np.testing.assert_allclose(sp[running], 12.0)
    retracting = np.array([s in ("DISARMED", "SAFE") for s in states])
    assert retracting.any() and np.all(np.isnan(sp[retracting]))
    assert set(recs[:, FIELD["armable"]]) <= {0.0, 1.0} and recs[-1, FIELD["armable"]] == 1.0


def test_the_loop_refuses_an_action_that_does_not_apply_in_its_state(link):
    src = "browser 01ab at 127.0.0.1"
    acts = [(0.5, {"id": 1, "action": "arm", "source": src}),
            (1.0, {"id": 2, "action": "retract", "source": src}),
            (1.5, {"id": 3, "action": "disarm", "source": src})]
    h, res = _run(link, 2.0, acts)
    acks = {e["id"]: e for e in _events(link) if e["kind"] == "ack"}
    assert not acks[1]["ok"] and acks[1]["detail"].startswith("arm does not apply while RUNNING")
    assert acks[2]["ok"]
    assert not acks[3]["ok"] and "disarm does not apply while DISARMED" in acks[3]["detail"]
    assert not any("operator armed" in t.cause for t in res.transitions)
