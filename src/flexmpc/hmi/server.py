"""The HMI web server (aiohttp), run in its own process: the page, a WebSocket, the actions.

Every request needs the token (``?token=`` once, which sets a same-site cookie, then the cookie;
or ``Authorization: Bearer TOKEN``); without it: 401 and no data.  Twenty times a second the
server reads the loop's rings and sends one frame (new trace points, decimated; current values;
counts; loop figures; the lock) to every page through a bounded per-page queue: a slow page loses
frames, it never slows the server or, in the other process, the loop.
"""

from __future__ import annotations

import asyncio
import hmac
import itertools
import json
import logging
import os
import secrets
import time
from dataclasses import asdict, dataclass, field
from importlib import resources

import numpy as np
from aiohttp import WSMsgType, web

# The imports, __all__ and logger are alike in shape to runtime/opcua_client.py's preamble
# (a duplicated-code report pairs them): module boilerplate, nothing to share.
from flexmpc.hmi.protocol import (
    ACTIONS,
    CONFIRMED_ACTIONS,
    FIELD,
    INBOX_SLOTS,
    LOCKED_ACTIONS,
)
from flexmpc.hmi.ring import SlotRing
from flexmpc.hmi.state import ControlLock, RunView

__all__ = ["HmiConfig", "HmiServer", "COOKIE"]

_log = logging.getLogger("flexmpc.hmi")
COOKIE = "flexmpc_hmi_token"
_STATIC = {
    "hmi.js": "application/javascript",
    "hmi.css": "text/css",
    "uPlot.iife.min.js": "application/javascript",
    "uPlot.min.css": "text/css",
    "uPlot.LICENSE.txt": "text/plain",
}
_TRACE = (("t", "time_s"), ("fi", "force_inner_N"), ("fo", "force_outer_N"),
          ("ri", "ref_inner_N"), ("ro", "ref_outer_N"), ("ui", "u_inner_V"), ("uo", "u_outer_V"))


@dataclass
class HmiConfig:
    """Everything the HMI process needs (JSON-ready: it crosses to the process as text).

    Attributes
    ----------
    host, port : str, int
        Bind address (port 0: any free port).
    token : str
        The access token.
    rings : dict
        Shared-memory names of the ``records``, ``events`` and ``inbox`` rings.
    setpoint_range_N : list of float
        Allowed set points (low, high), N.
    cert_path, key_path : str or None
        TLS certificate (DER or PEM) and key (PEM); ``None``: plain HTTP.
    info : dict
        Shown on the page: controller, model (file, box, force range), machine, period, retract.
    update_hz : float
        Frames per second sent to each page.
    trace_stride : int
        Every ``trace_stride``-th period goes into the charts.
    """

    host: str = "127.0.0.1"
    port: int = 8050
    token: str = ""
    rings: dict = field(default_factory=dict)
    setpoint_range_N: list = field(default_factory=lambda: [0.0, 30.0])
    cert_path: str | None = None
    key_path: str | None = None
    info: dict = field(default_factory=dict)
    update_hz: float = 20.0
    trace_stride: int = 2

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> HmiConfig:
        return cls(**json.loads(text))


class _Client:
    def __init__(self, cid: str, source: str, ws: web.WebSocketResponse) -> None:
        self.id = cid
        self.source = source
        self.ws = ws
        self.queue: asyncio.Queue[str] = asyncio.Queue(maxsize=8)
        self.dropped = 0

    def offer(self, msg: str) -> None:
        if self.queue.full():  # a slow page: drop its oldest frame
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(msg)


class HmiServer:
    """The web application over the loop's rings.

    Parameters
    ----------
    config : HmiConfig
    """

    def __init__(self, config: HmiConfig) -> None:
        self.config = config
        r = config.rings
        self.records = SlotRing(name=r["records"])
        self.events = SlotRing(name=r["events"])
        self.inbox = SlotRing(name=r["inbox"])
        self.view = RunView()
        self.lock = ControlLock()
        self.clients: dict[str, _Client] = {}
        self._ids = itertools.count(1)
        self._action_ids = itertools.count(1)
        self._frame = 0
        self._stats: dict = {}
        self.ended = False
        self.static = resources.files("flexmpc.hmi") / "static"

    # --------------------------------------------------------------------------------- app
    def app(self) -> web.Application:
        app = web.Application(middlewares=[self._auth], client_max_size=64 * 1024)
        app.router.add_get("/", self.index)
        app.router.add_get("/static/{name}", self.static_file)
        app.router.add_get("/ws", self.websocket)
        app.router.add_get("/api/state", self.state)
        app.router.add_post("/api/lock", self.lock_action)
        app.router.add_post("/api/action", self.action)
        app.router.add_get("/api/trace.csv", self.trace_csv)
        app.router.add_get("/api/events.jsonl", self.events_jsonl)
        app.on_startup.append(self._start_poll)
        app.on_shutdown.append(self._close_clients)
        return app

    @web.middleware
    async def _auth(self, request: web.Request, handler):
        token = self.config.token
        given = (
            request.query.get("token")
            or request.cookies.get(COOKIE)
            or request.headers.get("Authorization", "").removeprefix("Bearer ").strip()
        )
        if not given or not hmac.compare_digest(given.encode(), token.encode()):
            return web.Response(status=401, text="401: this HMI needs its access token\n")
        if request.path == "/" and "token" in request.query:  # as Jupyter: token -> cookie
            resp = web.HTTPFound("/")
            resp.set_cookie(COOKIE, token, httponly=True, samesite="Strict",
                            secure=self.config.cert_path is not None)
            return resp
        origin = request.headers.get("Origin")
        if origin is not None and origin.split("://", 1)[-1] != request.host:
            return web.Response(status=403, text="403: cross-origin request refused\n")
        resp = await handler(request)
        resp.headers.setdefault("Cache-Control", "no-store")
        resp.headers["X-Frame-Options"] = "DENY"
        resp.headers["Referrer-Policy"] = "no-referrer"
        resp.headers["X-Content-Type-Options"] = "nosniff"
        resp.headers["Content-Security-Policy"] = (
            "default-src 'self'; connect-src 'self'; img-src 'self' data:; "
            "style-src 'self'; script-src 'self'; frame-ancestors 'none'"
        )
        return resp

    # ------------------------------------------------------------------------------ routes
    async def index(self, request: web.Request) -> web.Response:
        html = (self.static / "index.html").read_text(encoding="utf-8")
        return web.Response(text=html, content_type="text/html")

    async def static_file(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in _STATIC:
            raise web.HTTPNotFound()
        body = (self.static / name).read_bytes()
        return web.Response(body=body, content_type=_STATIC[name],
                            headers={"Cache-Control": "private, max-age=3600"})

    async def state(self, request: web.Request) -> web.Response:
        return web.json_response(self._snapshot(), dumps=_dumps)

    async def trace_csv(self, request: web.Request) -> web.Response:
        return web.Response(text=self.view.trace_csv(), content_type="text/csv", headers={
            "Content-Disposition": 'attachment; filename="flexmpc-hmi-trace.csv"'})

    async def events_jsonl(self, request: web.Request) -> web.Response:
        return web.Response(text=self.view.events_jsonl(), content_type="application/x-ndjson",
                            headers={"Content-Disposition":
                                     'attachment; filename="flexmpc-hmi-events.jsonl"'})

    async def websocket(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=4096)
        await ws.prepare(request)
        cid = f"{next(self._ids):02d}{secrets.token_hex(2)}"
        client = _Client(cid, f"browser {cid} at {request.remote}", ws)
        self.clients[cid] = client
        await ws.send_str(_dumps(self._hello(client)))
        sender = asyncio.create_task(self._send(client))
        try:
            async for msg in ws:  # the page sends nothing we need; read to see it close
                if msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
        finally:
            sender.cancel()
            self.clients.pop(cid, None)
            if self.lock.release(cid):
                self._note({"kind": "lock", "detail": f"control lock released: {client.source} left"})
        return ws

    async def lock_action(self, request: web.Request) -> web.Response:
        body = await _json_body(request)
        client = self.clients.get(str(body.get("client", "")))
        if client is None:
            return _error(403, "unknown client: open the HMI page first")
        if body.get("take"):
            if not self.lock.take(client.id, client.source):
                return _error(409, f"the control lock is held by {self.lock.holder_source}")
            self._note({"kind": "lock", "detail": f"control lock taken by {client.source}"})
        elif self.lock.release(client.id):
            self._note({"kind": "lock", "detail": f"control lock released by {client.source}"})
        self._broadcast_lock()
        return web.json_response({"lock": self.lock.as_dict()})

    async def action(self, request: web.Request) -> web.Response:
        body = await _json_body(request)
        name = body.get("action")
        if name not in ACTIONS:
            return _error(400, f"action {name!r} is not one of {', '.join(ACTIONS)}")
        client = self.clients.get(str(body.get("client", "")))
        source = client.source if client is not None else f"request from {request.remote}"
        if name in LOCKED_ACTIONS:
            if client is None or self.lock.holder != client.id:
                return _error(409, f"{name} needs the control lock"
                              + (f" (held by {self.lock.holder_source})" if self.lock.holder else ""))
        if name in CONFIRMED_ACTIONS and body.get("confirmed") is not True:
            return _error(400, f"{name} needs a confirmation (confirmed: true)")
        act = {"action": name, "source": source}
        if name == "setpoint":
            lo, hi = self.config.setpoint_range_N
            try:
                sp = [float(body["inner_N"]), float(body["outer_N"])]
            except (KeyError, TypeError, ValueError):
                return _error(400, "setpoint needs numbers inner_N and outer_N, N")
            if not all(np.isfinite(v) and lo <= v <= hi for v in sp):
                return _error(400, f"set point {sp} N is outside the allowed [{lo:g}, {hi:g}] N")
            act["inner_N"], act["outer_N"] = sp
        if self.ended:
            return _error(409, "the run has ended")
        if self.inbox.written - self.inbox.consumed >= INBOX_SLOTS:
            return _error(503, "the loop has not taken the previous actions yet; try again")
        act["id"] = next(self._action_ids)
        self.inbox.write_bytes(json.dumps(act).encode())
        self._note({"kind": "request", "id": act["id"], "action": name, "source": source,
                    "detail": {k: v for k, v in act.items() if k.endswith("_N")}})
        return web.json_response({"queued": True, "id": act["id"]}, status=202)

    # ------------------------------------------------------------------------- live channel
    def _hello(self, client: _Client) -> dict:
        rec = self.view.recent(int(30.0 / self._period_s()))[:: self.config.trace_stride]
        return {
            "type": "hello", "client": client.id, "source": client.source,
            "info": self.config.info, "setpoint_range_N": self.config.setpoint_range_N,
            "trace": _trace(rec), "events": list(self.view.events)[-100:],
            **self._snapshot(),
        }

    def _period_s(self) -> float:
        return float(self.config.info.get("period_s") or 0.01)

    def _snapshot(self) -> dict:
        return {
            "now": self.view.now(), "counts": self.view.status_counts,
            "sources": self.view.source_counts, "stats": self._stats or self.view.loop_stats(),
            "rmse_N": self.view.rmse_N(), "lock": self.lock.as_dict(),
            "clients": len(self.clients), "ended": self.ended,
        }

    async def _send(self, client: _Client) -> None:
        try:
            while True:
                msg = await client.queue.get()
                await client.ws.send_str(msg)
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass

    def _note(self, event: dict) -> None:
        event.setdefault("wall_time", time.time())
        self.view.add_event(event)
        _log.info("%s", event)
        msg = _dumps({"type": "event", "event": event})
        for c in list(self.clients.values()):
            c.offer(msg)

    def _broadcast_lock(self) -> None:
        msg = _dumps({"type": "lock", "lock": self.lock.as_dict(), "clients": len(self.clients)})
        for c in list(self.clients.values()):
            c.offer(msg)

    async def _start_poll(self, app: web.Application) -> None:
        app["poll"] = asyncio.create_task(self._poll())

    async def _close_clients(self, app: web.Application) -> None:
        app["poll"].cancel()
        for c in list(self.clients.values()):
            await c.ws.close()

    async def _poll(self) -> None:
        dt = 1.0 / self.config.update_hz
        stride = self.config.trace_stride
        parent = os.getppid()
        empty = np.empty((0, len(FIELD)))
        while True:
            t_next = time.perf_counter() + dt
            recs = self.records.read_floats()
            self.view.lost = self.records.lost
            keep = empty
            if recs:
                self.view.add_records(recs)
                arr = np.asarray(recs)
                keep = arr[arr[:, FIELD["k"]] % stride == 0]
            for raw in self.events.read_bytes():
                try:
                    self._note(json.loads(raw.decode()))
                except (ValueError, UnicodeDecodeError):
                    pass
            if self.records.writer_closed and not self.ended:
                self.ended = True
                self._note({"kind": "end", "detail": "the run has ended"})
            self._frame += 1
            if self._frame % max(1, int(self.config.update_hz // 2)) == 1 or not self._stats:
                self._stats = self.view.loop_stats()
            if self.clients:
                frame = {"type": "frame", "seq": self._frame, "trace": _trace(keep),
                         **self._snapshot()}
                msg = _dumps(frame)
                for c in list(self.clients.values()):
                    c.offer(msg)
            if os.getppid() != parent:  # the loop's process is gone
                return
            await asyncio.sleep(max(0.0, t_next - time.perf_counter()))


def _trace(rec: np.ndarray) -> dict:
    out = {}
    for key, name in _TRACE:
        col = rec[:, FIELD[name]]
        out[key] = [round(float(v), 4) if np.isfinite(v) else None for v in col]
    return out


def _dumps(obj) -> str:
    return json.dumps(obj, separators=(",", ":"), default=str)


def _error(status: int, message: str) -> web.Response:
    return web.json_response({"error": message}, status=status)


async def _json_body(request: web.Request) -> dict:
    try:
        body = await request.json()
    except (ValueError, UnicodeDecodeError):
        raise web.HTTPBadRequest(text="the body must be a JSON object") from None
    if not isinstance(body, dict):
        raise web.HTTPBadRequest(text="the body must be a JSON object")
    return body
