"""Who may act on the HMI, and what a hostile or broken client can do to it (issue 22, D1-D7).

An HMI server runs in this process over fresh rings with a simulated clock (its sessions and
its lock's lease); requests are raw bytes over sockets, as an attacker on the host sends them.
"""

from __future__ import annotations

import asyncio
import errno
import json
import logging
import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexmpc.hmi.server import COOKIE, HEADER_TIMEOUT_S, MAX_CONNECTIONS, PAGE_HEADER
from tests.conftest import examples, wait_until
from tests.hmi._inproc import SECRET_A, SECRET_B, TOKEN, InProc

pytestmark = pytest.mark.network

SP = {"action": "setpoint", "inner_N": 12, "outer_N": 12, "confirmed": True}


@pytest.fixture
def hmi():
    h = InProc()
    yield h
    h.close()


def _ws_messages(h: InProc, secret: str | None, then=None, n_after: int = 3) -> list[dict]:
    """Open a live channel (as the page: sending ``secret``), call ``then()``, collect messages."""
    import aiohttp

    async def go():
        out = []
        async with aiohttp.ClientSession() as s, s.ws_connect(
                f"http://127.0.0.1:{h.port}/ws", headers={"Authorization": f"Bearer {TOKEN}"}) as ws:
            out.append(json.loads((await ws.receive(timeout=10)).data))
            if secret is not None:
                await ws.send_str(json.dumps({"type": "page", "page": secret}))
                while out[-1].get("type") != "page":
                    out.append(json.loads((await ws.receive(timeout=10)).data))
            if then is not None:
                await asyncio.get_running_loop().run_in_executor(None, then, out)
            for _ in range(n_after):
                out.append(json.loads((await ws.receive(timeout=10)).data))
        return out

    return asyncio.run(go())


# ------------------------------------------------------------------------------------ D1
def test_another_page_cannot_act_with_the_holders_broadcast_id(hmi):
    """D1: the lock holder's public id is all another page learns; with it (as ``client`` in
    the body, as it was) it can neither act nor release nor take; the record names the actor."""
    code, body = hmi.post("/api/lock", {"take": True}, page=SECRET_A)
    assert code == 200
    holder = body["lock"]["holder"]
    seen = _ws_messages(hmi, SECRET_B)  # page B: what every page receives
    text = json.dumps(seen)
    assert SECRET_A not in text and SECRET_B not in text  # no secret is ever sent to a page
    assert seen[-1]["type"] in ("frame", "lock", "event", "page") and holder in text
    # page B, with its own secret and the holder's public id wherever it might be taken
    for attempt in ({"client": holder}, {"client": holder, "page": holder}):
        assert hmi.post("/api/action", {**SP, **attempt}, page=SECRET_B)[0] == 409
        assert hmi.post("/api/lock", {"take": False, **attempt}, page=SECRET_B)[0] == 200
        assert hmi.server.lock.holder == holder
        assert hmi.post("/api/lock", {"take": True, **attempt}, page=SECRET_B)[0] == 409
        assert hmi.post("/api/action", {**SP, **attempt}, page=holder.ljust(32, "0"))[0] == 409
    assert hmi.post("/api/action", SP)[0] == 409  # the token alone does not hold the lock
    assert hmi.post("/api/action", SP, page=SECRET_A)[0] == 202
    assert hmi.post("/api/action", {"action": "retract"}, page=SECRET_B)[0] == 202
    reqs = [e for e in hmi.events() if e["kind"] == "request"]
    assert reqs[0]["action"] == "setpoint" and reqs[0]["source"].startswith(f"browser {holder}")
    assert reqs[1]["action"] == "retract" and holder not in reqs[1]["source"]
    inbox = [json.loads(b) for b in hmi.link.inbox.read_bytes()]
    assert [a["source"] for a in inbox] == [r["source"] for r in reqs]


def test_a_malformed_page_secret_is_400(hmi):
    for bad in ("short", "x" * 200, "a" * 31 + "!", ""):
        assert hmi.post("/api/lock", {"take": True}, page=bad)[0] == 400
    assert hmi.post("/api/lock", {"take": True})[0] == 403
    assert hmi.post("/api/lock", {"take": "yes"}, page=SECRET_A)[0] == 400


def test_the_lock_survives_a_reload_and_expires_unseen(hmi):
    """D1: the page's live channel keeps the lease; 10 s unseen (simulated) frees the lock."""
    assert hmi.post("/api/lock", {"take": True}, page=SECRET_A)[0] == 200
    holder = hmi.server.lock.holder

    def later(out):  # while page A's channel is open the lease holds, however long
        hmi.clock.advance(30.0)
        ticks = hmi.server._frame
        wait_until(lambda: hmi.server._frame >= ticks + 3, "3 of the server's 20 Hz ticks")
        out.append({"type": "mark", "holder": hmi.server.lock.holder})

    msgs = _ws_messages(hmi, SECRET_A, later, n_after=1)
    assert msgs[[m["type"] for m in msgs].index("page")]["page"] == holder
    assert {"type": "mark", "holder": holder} in msgs
    # the page closed (a reload): another page may not take the lock within the lease ...
    hmi.clock.advance(9.0)
    assert hmi.post("/api/lock", {"take": True}, page=SECRET_B)[0] == 409
    # ... the reloaded page (same secret, from sessionStorage) is seen again, and holds it
    msgs = _ws_messages(hmi, SECRET_A, n_after=1)
    assert msgs[[m["type"] for m in msgs].index("page")]["lock"]["holder"] == holder
    hmi.clock.advance(10.5)
    wait_until(lambda: hmi.server.lock.holder is None, "the lock freed by the server's next tick")
    assert any("unseen for 10 s" in str(e.get("detail")) for e in hmi.events())
    assert hmi.post("/api/lock", {"take": True}, page=SECRET_B)[0] == 200


# ------------------------------------------------------------------------------------ D2
def test_the_cookie_is_a_session_value_not_the_token(hmi):
    """D2: browsers send a host's cookies to all its ports: the cookie must not be the token.
    It is HttpOnly, SameSite=Strict, ends after its idle time and when the server stops."""
    code, headers, _ = hmi.request("GET", f"/?token={TOKEN}", token=None)
    assert code == 302 and headers["location"] == ["/"]
    (cookie,) = headers["set-cookie"]
    assert TOKEN not in cookie
    assert cookie.startswith(f"{COOKIE}=") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    value = cookie.split(";")[0].split("=", 1)[1]
    assert len(value) >= 32
    code, _, body = hmi.request("GET", "/api/state", token=None,
                                headers={"Cookie": f"{COOKIE}={value}"})
    assert code == 200 and json.loads(body)["lock"]["holder"] is None
    assert hmi.request("GET", "/api/state", token=None, headers={"Cookie": f"{COOKIE}={TOKEN}"})[0] == 401
    assert hmi.request("GET", "/api/state", token=None,
                       headers={"Cookie": f"flexmpc_hmi_token={TOKEN}"})[0] == 401
    hmi.clock.advance(hmi.config.session_idle_s + 1)  # unused for longer than its idle time
    assert hmi.request("GET", "/api/state", token=None,
                       headers={"Cookie": f"{COOKIE}={value}"})[0] == 401
    code, headers, _ = hmi.request("GET", f"/?token={TOKEN}", token=None)
    value = headers["set-cookie"][0].split(";")[0].split("=", 1)[1]
    assert len(hmi.server.sessions) == 1
    hmi.run(hmi.runner.shutdown())  # the server stops: every session ends
    assert len(hmi.server.sessions) == 0


# ------------------------------------------------------------------------------------ D4
@pytest.mark.wallclock  # the server's header timeout is an asyncio timer on the wall clock
def test_a_request_that_never_finishes_its_headers_is_closed():
    """D4: half a request's headers are closed after the header timeout (lowered here to 1 s;
    this measures real time: a margin of 4 s for a loaded two-core machine)."""
    assert HEADER_TIMEOUT_S <= 10.0
    h = InProc(header_timeout_s=1.0)
    try:
        with socket.create_connection(("127.0.0.1", h.port), timeout=20) as s:
            t0 = time.monotonic()
            s.sendall(b"GET /api/state HTTP/1.1\r\nHost: x\r\nAuthori")
            assert s.recv(100) == b""  # closed by the server
            assert time.monotonic() - t0 < 1.0 + 4.0
        assert h.request("GET", "/api/state")[0] == 200
    finally:
        h.close()


def test_connections_beyond_the_limit_are_refused_without_a_traceback(caplog):
    """D4: at most max_connections open (64 by default); more get 503 and are closed; once the
    flood ends a real request is served; no traceback in the log."""
    assert MAX_CONNECTIONS <= 64
    h = InProc(max_connections=4)
    caplog.set_level(logging.DEBUG)
    try:
        held = [socket.create_connection(("127.0.0.1", h.port), timeout=10) for _ in range(4)]
        for s in held:
            s.sendall(b"GET / HTTP/1.1\r\n")  # half a request each
        wait_until(lambda: len(h.runner.server.connections) == 4, "the 4 connections accepted")
        for _ in range(20):
            assert h.request("GET", "/api/state")[0] == 503
        for s in held:
            s.close()
        wait_until(lambda: not h.runner.server.connections, "the 4 connections closed")
        assert h.request("GET", "/api/state")[0] == 200
    finally:
        h.close()
    assert not [r for r in caplog.records if r.exc_info or r.levelno >= logging.ERROR]
    refused = [r for r in caplog.records if "refused a connection" in r.getMessage()]
    assert 1 <= len(refused) <= 2  # one warning per 10 s, with the count


def test_failed_accepts_are_one_warning_not_a_traceback_each(hmi, caplog):
    """D4: out of descriptors, asyncio reports each failed accept() with a traceback; the HMI
    logs one line per 10 s."""
    caplog.set_level(logging.DEBUG)

    async def flood():
        loop = asyncio.get_running_loop()
        for _ in range(3000):
            loop.call_exception_handler({
                "message": "socket.accept() out of system resource",
                "exception": OSError(errno.EMFILE, "Too many open files"),
            })

    hmi.run(flood())
    assert not [r for r in caplog.records if r.exc_info or r.levelno >= logging.ERROR]
    assert len([r for r in caplog.records if "accept() failed" in r.getMessage()]) == 1


# ------------------------------------------------------------------------------------ D5
@pytest.mark.parametrize("header", [
    b"Authorization: Bearer \xff\xfe\xfd",
    b"Authorization: Bearer " + TOKEN.encode() + b"\xff",
    b"Cookie: " + COOKIE.encode() + b"=\xff\xfe",
    b"Cookie: \x80\x81=\xc3\x28; " + COOKIE.encode() + b"=x",
    b"X-HMI-Page: \xff" * 1,
])
def test_non_utf8_credentials_are_401_not_500(hmi, header, caplog):
    """D5: non-UTF-8 bytes in Authorization or Cookie: 401 (no token), never a traceback."""
    for path in (b"/api/state", b"/api/action"):
        code, _, _ = hmi.raw(b"POST " + path + b" HTTP/1.1\r\nHost: x\r\nConnection: close\r\n"
                             + header + b"\r\nContent-Length: 2\r\n\r\n{}")
        assert code in (400, 401, 405), code
    assert not [r for r in caplog.records if r.exc_info or r.levelno >= logging.ERROR]


def test_deep_json_huge_numbers_and_bad_bytes_are_400(hmi, caplog):
    """D5: 30000-deep JSON, a 400-digit set point, NaN, non-UTF-8 bodies: 400, never 500."""
    assert hmi.post("/api/lock", {"take": True}, page=SECRET_A)[0] == 200
    for raw in (b"[" * 30000 + b"]" * 30000, b'{"a":' * 9000 + b"1" + b"}" * 9000,
                b"\xff\xfe{}", b'{"action": NaN}', b"1" * 5000):
        for path in ("/api/action", "/api/lock"):
            assert hmi.post(path, raw, page=SECRET_A)[0] == 400, (path, raw[:20])
    for big in ("9" * 400, "-" + "9" * 400, "1e400", "9" * 4400):
        raw = '{"action": "setpoint", "confirmed": true, "inner_N": ' + big + ', "outer_N": 12}'
        code, body = hmi.post("/api/action", raw.encode(), page=SECRET_A)
        assert code == 400, (big[:10], body)
    assert not [r for r in caplog.records if r.exc_info or r.levelno >= logging.ERROR]


# ------------------------------------------------------------------------------------ D6
@pytest.mark.parametrize("value", ['"12"', '" 12 "', '"1_2"', "true", "false", "null", "[12]",
                                   '{"v": 12}', '"12.0"', '"0x0c"'])
def test_set_points_are_json_numbers_only(hmi, value):
    """D6: strings, booleans and others are refused, as the page only ever sends numbers."""
    assert hmi.post("/api/lock", {"take": True}, page=SECRET_A)[0] == 200
    raw = '{"action": "setpoint", "confirmed": true, "inner_N": ' + value + ', "outer_N": 12}'
    code, body = hmi.post("/api/action", raw.encode(), page=SECRET_A)
    assert code == 400 and "JSON numbers" in body["error"]
    assert hmi.link.inbox.read_bytes() == []
    assert hmi.post("/api/action", {**SP, "inner_N": 12.5}, page=SECRET_A)[0] == 202


# ------------------------------------------------------------------------------------ fuzz
_HEADER_NAMES = st.sampled_from([b"Authorization", b"Cookie", b"X-HMI-Page", b"Origin",
                                 b"Content-Type", b"Host", b"Accept", b"X-Any"])
_HEADER_VALUES = st.one_of(
    st.binary(max_size=80).map(lambda b: b.replace(b"\r", b"").replace(b"\n", b"")),
    st.sampled_from([b"Bearer " + TOKEN.encode(), COOKIE.encode() + b"=abc",
                     SECRET_A.encode(), b"http://elsewhere.example", b"\xff" * 10]),
)
_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=12),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
    max_leaves=12,
)
_BODIES = st.one_of(
    st.binary(max_size=200),
    _JSON.map(lambda v: json.dumps(v).encode()),
    st.fixed_dictionaries({"action": st.sampled_from(["arm", "disarm", "retract", "setpoint", 1]),
                           "confirmed": st.sampled_from([True, False, "true", 1]),
                           "inner_N": _JSON, "outer_N": _JSON, "take": _JSON}).map(
        lambda d: json.dumps(d).encode()),
)


@pytest.fixture(scope="module")
def fuzzed():
    h = InProc()
    yield h
    h.close()


@settings(max_examples=examples(150), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(method=st.sampled_from([b"GET", b"POST", b"PUT"]),
       path=st.sampled_from([b"/", b"/api/state", b"/api/action", b"/api/lock", b"/ws",
                             b"/static/hmi.js", b"/static/../x", b"/?token=" + TOKEN.encode(),
                             b"/api/action?token=%ff%fe", b"/%ff"]),
       headers=st.lists(st.tuples(_HEADER_NAMES, _HEADER_VALUES), max_size=5),
       auth=st.booleans(), page=st.booleans(), body=_BODIES)
def test_fuzz_requests_never_500_never_a_traceback(fuzzed, caplog, method, path, headers, auth,
                                                   page, body):
    """Any bodies and header bytes: an answer below 500 (or 503 when the loop is full), and no
    traceback or error in the log."""
    caplog.set_level(logging.DEBUG)
    head = method + b" " + path + b" HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n"
    if auth:
        head += b"Authorization: Bearer " + TOKEN.encode() + b"\r\n"
    if page:
        head += PAGE_HEADER.encode() + b": " + SECRET_A.encode() + b"\r\n"
    for k, v in headers:
        head += k + b": " + v + b"\r\n"
    head += b"Content-Length: " + str(len(body)).encode() + b"\r\n\r\n"
    code, _, _ = fuzzed.raw(head + body)
    assert code == 503 or 200 <= code < 500, code
    fuzzed.link.inbox.read_bytes()  # the loop takes what was queued
    bad = [r for r in caplog.records if r.exc_info or r.levelno >= logging.ERROR]
    assert not bad, [r.getMessage() for r in bad]
