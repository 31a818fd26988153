"""The server's side of the state and the alarms: actions refused where they do not apply, the
alarms fed from the loop's events, acknowledgement through ``/api/ack`` only with the lock, the
alarm journal in the events download.  An HMI server in this process over rings the test writes
as the loop would."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from flexmpc.hmi.protocol import ACTION_STATES, FIELD, FIELDS, STATES, action_refusal
from tests.hmi._inproc import SECRET_A, SECRET_B, InProc

pytestmark = pytest.mark.network

SP = {"action": "setpoint", "inner_N": 12, "outer_N": 12, "confirmed": True}


@pytest.fixture
def hmi():
    h = InProc()
    h.k = 0
    yield h
    h.close()


def _until(pred, what: str, timeout_s: float = 10.0):
    """Wait for ``pred()`` (the server polls the rings 20 times a second)."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def _period(h: InProc, state: str) -> None:
    """One record of the loop in ``state``; wait until the server has it."""
    rec = np.zeros(len(FIELDS))
    rec[FIELD["k"]] = h.k
    rec[FIELD["time_s"]] = 0.01 * h.k
    rec[FIELD["state"]] = STATES.index(state)
    rec[FIELD["wall_time_s"]] = time.time()
    h.k += 1
    h.link.records.write_floats(rec)
    _until(lambda: h.server.view.latest is not None
           and int(h.server.view.latest[FIELD["k"]]) == h.k - 1, "the record read")


def _event(h: InProc, event: dict) -> None:
    n = len(h.server.alarms.journal)
    h.link.events.write_bytes(json.dumps({"wall_time": time.time(), **event}).encode())
    _until(lambda: any(e.get("cause") == event.get("cause") and e.get("kind") == event["kind"]
                       for e in h.events()) or len(h.server.alarms.journal) != n, "the event read")


def _transition(h: InProc, frm: str, to: str, cause: str) -> None:
    _event(h, {"kind": "transition", "time_s": 1.0, "from": frm, "to": to, "cause": cause})
    _period(h, to)


@pytest.mark.parametrize("action", ["arm", "disarm", "setpoint"])
def test_an_action_is_refused_by_the_server_where_it_does_not_apply(hmi, action):
    assert hmi.post("/api/lock", {"take": True}, page=SECRET_A)[0] == 200
    body = {"action": action, "confirmed": True, "inner_N": 12, "outer_N": 12}
    for state in STATES:
        _period(hmi, state)
        code, answer = hmi.post("/api/action", body, page=SECRET_A)
        if state in ACTION_STATES[action]:
            assert code == 202, (state, answer)
        else:
            assert code == 409 and answer["error"] == action_refusal(action, state)
            assert f"{action} does not apply while {state}" in answer["error"]
    sent = [json.loads(raw)["action"] for raw in hmi.link.inbox.read_bytes()]
    assert sent == [action] * len(ACTION_STATES[action])  # only these reached the loop


def test_retract_is_never_refused_for_the_state(hmi):
    for state in STATES:
        _period(hmi, state)
        assert hmi.post("/api/action", {"action": "retract"})[0] == 202
        hmi.link.inbox.read_bytes()  # the loop takes it


def test_alarms_follow_the_loops_events_and_only_the_lock_holder_acknowledges(hmi):
    _period(hmi, "RUNNING")
    cause = "tracking loss: RMS error 0.81 / 0.22 N over the last 1.0 s, above 0.5 N"
    _event(hmi, {"kind": "fault", "fault": "tracking_loss", "time_s": 1.0, "cause": cause})
    _transition(hmi, "RUNNING", "DEGRADED", cause)
    _transition(hmi, "DEGRADED", "FALLBACK", cause)
    state = json.loads(hmi.request("GET", "/api/state")[2])["alarms"]
    assert [(a["tag"], a["state"], a["priority"]) for a in state["alarms"]] == [
        ("FALLBACK", "UNACK", 2), ("TRACKING_LOSS", "UNACK", 2), ("DEGRADED", "RTN_UNACK", 3)]
    assert state["top"] == "FALLBACK" and state["unacked"] == 3
    # no lock: refused, with who holds it; nothing changes
    code, body = hmi.post("/api/ack", {"tag": None}, page=SECRET_B)
    assert code == 409 and "needs the control lock" in body["error"] and "free" in body["error"]
    assert hmi.post("/api/lock", {"take": True}, page=SECRET_A)[0] == 200
    code, body = hmi.post("/api/ack", {"tag": "FALLBACK"}, page=SECRET_B)
    assert code == 409 and "held by browser" in body["error"]
    assert hmi.post("/api/ack", {"tag": "FALLBACK"})[0] == 409  # the token alone holds nothing
    assert hmi.server.alarms.as_dict()["unacked"] == 3
    # malformed: refused with the reason
    code, body = hmi.post("/api/ack", {"tag": 3}, page=SECRET_A)
    assert code == 400 and "tag must be" in body["error"]
    code, body = hmi.post("/api/ack", {"tag": "FIRE"}, page=SECRET_A)
    assert code == 409 and "no alarm is called 'FIRE'" in body["error"]
    # the holder: one, then all
    code, body = hmi.post("/api/ack", {"tag": "DEGRADED"}, page=SECRET_A)
    assert code == 200 and body["acknowledged"] == ["DEGRADED"]
    assert [a["tag"] for a in body["alarms"]["alarms"]] == ["FALLBACK", "TRACKING_LOSS"]
    code, body = hmi.post("/api/ack", {}, page=SECRET_A)
    assert code == 200 and body["acknowledged"] == ["FALLBACK", "TRACKING_LOSS"]
    assert {a["state"] for a in body["alarms"]["alarms"]} == {"ACKED"}  # still active
    # the operator arms: RUNNING ends both conditions; acknowledged, they leave the list
    _transition(hmi, "FALLBACK", "RUNNING", "operator armed (browser x)")
    assert hmi.server.alarms.listed() == []
    # the journal: every change, in the events download, with who acknowledged
    code, _, raw = hmi.request("GET", "/api/events.jsonl")
    journal = [json.loads(line) for line in raw.decode().splitlines() if '"alarm"' in line]
    whats = [(e["what"], e["tag"]) for e in journal]
    assert ("raised", "TRACKING_LOSS") in whats and ("cleared", "DEGRADED") in whats
    acks = [e for e in journal if e["what"] == "acknowledged"]
    assert [e["tag"] for e in acks] == ["DEGRADED", "FALLBACK", "TRACKING_LOSS"]
    assert all(e["source"].startswith("browser ") for e in acks)


def test_the_page_learns_where_each_action_applies(hmi):
    import asyncio

    import aiohttp

    from tests.hmi._inproc import TOKEN

    async def hello():
        async with aiohttp.ClientSession() as s, s.ws_connect(
                f"http://127.0.0.1:{hmi.port}/ws", headers={"Authorization": f"Bearer {TOKEN}"}) as ws:
            return json.loads((await ws.receive(timeout=10)).data)

    h = asyncio.run(hello())
    assert h["action_states"] == {k: [s for s in STATES if s in v]
                                  for k, v in ACTION_STATES.items()}
    assert h["alarms"] == {"version": 0, "alarms": [], "unacked": 0, "top": None}
