"""The HMI over HTTP: the token on every request and on the live channel, server-side checks of
actions, offline assets, HTTPS off loopback; bad options refused with exit status 2."""

from __future__ import annotations

import asyncio
import http.client
import json
import re
import socket
import ssl
import time
import urllib.request

import pytest

from flexmpc.cli import main
from flexmpc.hmi.server import COOKIE
from tests.hmi.conftest import TOKEN, LiveHmi

pytestmark = pytest.mark.network

PATHS = ("/", "/static/hmi.js", "/static/uPlot.iife.min.js", "/api/state", "/api/trace.csv",
         "/api/events.jsonl", "/ws")


@pytest.fixture(scope="module")
def hmi(hmi_model):
    h = LiveHmi(["--model", str(hmi_model), "--controller", "pid", "--duration-s", "300"])
    yield h
    h.stop()


def test_every_path_needs_the_token(hmi):
    for path in PATHS:
        for token in (None, "not-the-token-at-all"):
            code, body = hmi.get(path, token)
            assert code == 401, path
            assert b"force" not in body and b"{" not in body
    code, body = hmi.post("/api/action", {"action": "retract"}, token=None)
    assert code == 401
    time.sleep(0.3)
    assert not any(e.get("action") == "retract" for e in hmi.events())


def test_token_in_the_address_becomes_a_strict_cookie(hmi):
    class NoRedirect(urllib.request.HTTPRedirectHandler):
        def redirect_request(self, *a, **k):
            return None

    opener = urllib.request.build_opener(NoRedirect)
    try:
        opener.open(hmi.url, timeout=10)
    except urllib.error.HTTPError as e:
        with e:
            assert e.code == 302 and e.headers["Location"] == "/"
            cookie = e.headers["Set-Cookie"]
    assert cookie.startswith(f"{COOKIE}=") and "HttpOnly" in cookie
    assert "SameSite=Strict" in cookie and TOKEN not in cookie  # a session value, not the token
    session = cookie.split(";")[0].split("=", 1)[1]
    req = urllib.request.Request(hmi.base + "/api/state", headers={"Cookie": f"{COOKIE}={session}"})
    with urllib.request.urlopen(req, timeout=10) as r:
        assert json.loads(r.read())["now"] is not None


def test_the_page_loads_nothing_from_elsewhere(hmi):
    code, body = hmi.get("/", TOKEN)
    assert code == 200
    html = body.decode()
    refs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert refs and all(r.startswith("/") or r.startswith("data:") for r in refs), refs
    for ref in refs:
        if ref.startswith("/static/"):
            assert hmi.get(ref, TOKEN)[0] == 200
    code, js = hmi.get("/static/hmi.js", TOKEN)
    assert b"http://" not in js and b"https://" not in js
    code, lic = hmi.get("/static/uPlot.LICENSE.txt", TOKEN)
    assert code == 200 and b"MIT License" in lic


def test_actions_are_checked_on_the_server(hmi):
    assert hmi.post("/api/action", {"action": "launch"})[0] == 400
    code, body = hmi.post("/api/action", {"action": "arm", "confirmed": True})
    assert code == 409 and "lock" in body["error"]
    code, body = hmi.post("/api/action", {"action": "setpoint", "inner_N": 12, "outer_N": 12})
    assert code == 409
    assert hmi.post("/api/lock", {"take": True, "client": "nobody"})[0] == 403  # no page secret
    req = urllib.request.Request(hmi.base + "/api/action", data=b"[not json", method="POST",
                                 headers={"Authorization": f"Bearer {TOKEN}"})
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(req, timeout=10)
    assert err.value.code == 400
    err.value.close()
    req = urllib.request.Request(hmi.base + "/api/state", headers={
        "Authorization": f"Bearer {TOKEN}", "Origin": "http://elsewhere.example"})
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(req, timeout=10)
    assert err.value.code == 403
    err.value.close()
    # retract needs neither lock nor page, and acts
    code, body = hmi.post("/api/action", {"action": "retract"})
    assert code == 202
    t_end = time.monotonic() + 10

    def acked(ev):
        return any(e.get("kind") == "ack" and e["action"] == "retract" and e["ok"] for e in ev)

    while time.monotonic() < t_end and not acked(hmi.events()):
        time.sleep(0.1)
    assert hmi.state()["now"]["state"] == "DISARMED"
    ev = hmi.events()
    req_ev = [e for e in ev if e.get("kind") == "request" and e["action"] == "retract"]
    assert req_ev and req_ev[-1]["source"].startswith("request from 127.0.0.1")
    assert any(e.get("kind") == "ack" and e["action"] == "retract" and e["ok"] for e in ev)


def test_the_live_channel_needs_the_token_and_sends_frames(hmi):
    import aiohttp

    async def go():
        async with aiohttp.ClientSession() as s:
            with pytest.raises(aiohttp.WSServerHandshakeError) as err:
                await s.ws_connect(hmi.base + "/ws")
            assert err.value.status == 401
            async with s.ws_connect(hmi.base + "/ws",
                                    headers={"Authorization": f"Bearer {TOKEN}"}) as ws:
                hello = json.loads((await ws.receive(timeout=10)).data)
                assert hello["type"] == "hello" and hello["info"]["controller"] == "pid"
                assert hello["info"]["model"]["force_range_N"]
                seqs = []
                while len(seqs) < 5:
                    m = json.loads((await ws.receive(timeout=10)).data)
                    if m["type"] == "frame":
                        seqs.append((m["seq"], m["now"]["k"]))
                return seqs

    seqs = asyncio.run(go())
    assert all(b[0] > a[0] and b[1] >= a[1] for a, b in zip(seqs, seqs[1:], strict=False))
    assert seqs[-1][1] > seqs[0][1]  # the loop's period index moves on


def test_csv_trace_download(hmi):
    code, body = hmi.get("/api/trace.csv", TOKEN)
    lines = body.decode().splitlines()
    assert code == 200 and lines[0].startswith("k,time_s,force_inner_N") and len(lines) > 50


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, needle", [
    (["hmi"], "--twin"),
    (["hmi", "--twin", "--controller", "pid", "--host", "0.0.0.0"], "HTTPS"),
    (["hmi", "--twin", "--controller", "pid", "--port", "70000"], "--port"),
    (["hmi", "--twin", "--controller", "pid", "--setpoint-range-N", "20", "10"],
     "--setpoint-range-N"),
    (["run", "--machine", "twin", "--hmi", "nonsense"], "--hmi"),
    (["run", "--machine", "twin", "--controller", "pid", "--setpoint-range-N", "5", "10"],
     "need --hmi"),
    (["hmi", "--twin", "--controller", "pid", "--hmi-cert", "missing.der", "--hmi-key",
      "missing.pem"], "does not exist"),
])
def test_bad_options_exit_2(args, needle, capsys):
    assert main(args + ["--duration-s", "1"]) == 2
    assert needle in capsys.readouterr().err


def test_short_token_and_busy_port_exit_2(monkeypatch, capsys):
    monkeypatch.setenv("FLEXMPC_HMI_TOKEN", "short")
    assert main(["hmi", "--twin", "--controller", "pid", "--duration-s", "1"]) == 2
    assert "FLEXMPC_HMI_TOKEN" in capsys.readouterr().err
    monkeypatch.setenv("FLEXMPC_HMI_TOKEN", TOKEN)
    import os

    policy = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc = main(["hmi", "--twin", "--controller", "pid", "--port", str(port), "--duration-s", "1"])
    assert rc == 2 and "HMI on 127.0.0.1" in capsys.readouterr().err
    # refused before the loop asked for real-time scheduling (this process keeps its own)
    if policy is not None:
        assert os.sched_getscheduler(0) == policy


def test_off_loopback_it_serves_https(tmp_path):
    assert main(["certs", "--out", str(tmp_path), "--name", "hmi"]) == 0
    h = LiveHmi(["--controller", "pid", "--host", "0.0.0.0", "--hmi-cert",
                 str(tmp_path / "hmi_cert.der"), "--hmi-key", str(tmp_path / "hmi_key.pem"),
                 "--duration-s", "60"])
    try:
        assert h.url.startswith("https://0.0.0.0:")
        ctx = ssl.create_default_context()
        ctx.check_hostname = False
        ctx.verify_mode = ssl.CERT_NONE
        base = h.base.replace("0.0.0.0", "127.0.0.1")
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(base + "/api/state", context=ctx, timeout=10)
        assert err.value.code == 401
        err.value.close()
        req = urllib.request.Request(base + "/api/state", headers={"Authorization": f"Bearer {TOKEN}"})
        with urllib.request.urlopen(req, context=ctx, timeout=10) as r:
            assert r.status == 200
        with pytest.raises((urllib.error.URLError, ConnectionError, http.client.HTTPException)):
            urllib.request.urlopen(base.replace("https", "http") + "/api/state", timeout=5)
    finally:
        h.stop()


def test_the_token_from_the_environment_is_not_in_the_output(hmi):
    """D3: the fixture's token comes from $FLEXMPC_HMI_TOKEN: it is not printed."""
    assert "HMI at http" in "".join(hmi.lines) and TOKEN not in "".join(hmi.lines)


def test_the_hmi_process_never_takes_the_loops_scheduling(hmi):
    import os

    import psutil

    loop = psutil.Process(hmi.proc.pid)
    kids = [c for c in loop.children(recursive=True) if "spawn_main" in " ".join(c.cmdline())]
    assert len(kids) == 1
    pid = kids[0].pid
    if hasattr(os, "sched_getscheduler"):
        assert os.sched_getscheduler(pid) == os.SCHED_OTHER
        assert len(os.sched_getaffinity(pid)) == len(os.sched_getaffinity(0))
    assert os.getpriority(os.PRIO_PROCESS, pid) >= 10
