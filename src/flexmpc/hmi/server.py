"""The HMI web server (aiohttp), run in its own process: the page, a WebSocket, the actions.

Every request needs the token (``?token=`` once, which the server exchanges for a session cookie
that is not the token, then the cookie; or ``Authorization: Bearer TOKEN``); without it: 401 and
no data.  What acts is a page's own secret (header ``X-HMI-Page``), which the server never sends
to any page; the control lock binds it.  Twenty times a second the server reads the loop's rings
and sends one frame (new trace points, decimated; current values; counts; loop figures; the lock)
to every page through a bounded per-page queue: a slow page loses frames, it never slows the
server or, in the other process, the loop.

The server's own limits: at most :data:`MAX_CONNECTIONS` connections (more are answered 503 and
closed), a request's headers (and an idle connection) within :data:`HEADER_TIMEOUT_S`, a body
within :data:`BODY_TIMEOUT_S`; a malformed request is answered 400 or 401, never 500.
"""

from __future__ import annotations

import asyncio
import errno
import hashlib
import hmac
import itertools
import json
import logging
import os
import re
import secrets
import time
from dataclasses import asdict, dataclass, field
from importlib import resources

import numpy as np
from aiohttp import WSMsgType, web
from aiohttp.http_exceptions import HttpProcessingError

# The imports, __all__ and logger are alike in shape to runtime/opcua_client.py's preamble
# (a duplicated-code report pairs them): module boilerplate, nothing to share.
from flexmpc.hmi.alarms import AlarmBook
from flexmpc.hmi.protocol import (
    ACTION_STATES,
    ACTIONS,
    CONFIRMED_ACTIONS,
    FIELD,
    INBOX_SLOTS,
    LOCKED_ACTIONS,
    STATES,
    action_refusal,
)
from flexmpc.hmi.ring import SlotRing
from flexmpc.hmi.state import ControlLock, RunView

__all__ = [
    "HmiConfig", "HmiServer", "Sessions", "COOKIE", "PAGE_HEADER", "MAX_CONNECTIONS",
    "HEADER_TIMEOUT_S", "BODY_TIMEOUT_S", "SESSION_IDLE_S", "LEASE_S", "POLL", "serve",
]

_log = logging.getLogger("flexmpc.hmi")
#: The session cookie (a random value the server hands out for a valid ``?token=``).
COOKIE = "flexmpc_hmi_session"
#: The request header carrying the page's own secret.
PAGE_HEADER = "X-HMI-Page"
#: Connections open at once (the live channels included); more are answered 503 and closed.
MAX_CONNECTIONS = 64
#: A connection must deliver a request's headers (or, idle, its next one) within this, s.
HEADER_TIMEOUT_S = 10.0
#: A request's body must arrive within this, s.
BODY_TIMEOUT_S = 10.0
#: A session unused (no request, no open live channel) this long ends, s.
SESSION_IDLE_S = 1800.0
#: Sessions kept at once (the oldest goes first).
MAX_SESSIONS = 256
#: The control lock's lease: a holder unseen this long loses it, s.
LEASE_S = 10.0
_SECRET = re.compile(r"[A-Za-z0-9_-]{32,128}")
#: The application's key of the task that polls the rings (it ends when the loop's process goes).
POLL = web.AppKey("poll", asyncio.Task)
_STATIC = {
    "hmi.js": "application/javascript",
    "hmi.css": "text/css",
    "uPlot.iife.min.js": "application/javascript",
    "uPlot.min.css": "text/css",
    "uPlot.LICENSE.txt": "text/plain",
}
#: The charts' series: the wall time (the page's one time base), the forces, the set points the
#: controller follows (nan, a gap, while not tracking) and the commands.
_TRACE = (("t", "wall_time_s"), ("fi", "force_inner_N"), ("fo", "force_outer_N"),
          ("ri", "sp_inner_N"), ("ro", "sp_outer_N"), ("ui", "u_inner_V"), ("uo", "u_outer_V"))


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
    max_connections, header_timeout_s, body_timeout_s, session_idle_s, lease_s
        The limits above (:data:`MAX_CONNECTIONS`, ...); tests lower them.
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
    max_connections: int = MAX_CONNECTIONS
    header_timeout_s: float = HEADER_TIMEOUT_S
    body_timeout_s: float = BODY_TIMEOUT_S
    session_idle_s: float = SESSION_IDLE_S
    lease_s: float = LEASE_S

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> HmiConfig:
        return cls(**json.loads(text))


class Sessions:
    """The session values handed out for a valid token: random, unused ones end after
    ``idle_s``; all end when the server stops.

    Parameters
    ----------
    idle_s : float
    clock : callable
        Monotonic time, s.
    limit : int
        Sessions kept at once (the least recently used goes first).
    """

    def __init__(self, idle_s: float = SESSION_IDLE_S, clock=time.monotonic,
                 limit: int = MAX_SESSIONS) -> None:
        self.idle_s = float(idle_s)
        self.clock = clock
        self.limit = int(limit)
        self._last: dict[str, float] = {}

    def new(self) -> str:
        """A new session value."""
        while len(self._last) >= self.limit:
            self._last.pop(min(self._last, key=self._last.get))
        value = secrets.token_urlsafe(32)
        self._last[value] = self.clock()
        return value

    def valid(self, value: str) -> bool:
        """Whether ``value`` is a live session (and mark it used)."""
        now = self.clock()
        for v, t in list(self._last.items()):
            if now - t > self.idle_s:
                del self._last[v]
        for v in self._last:
            if hmac.compare_digest(v.encode(), value.encode()):
                self._last[v] = now
                return True
        return False

    def touch(self, value: str | None) -> None:
        """Keep ``value`` alive (its page's live channel is open)."""
        if value in self._last:
            self._last[value] = self.clock()

    def revoke_all(self) -> None:
        """End every session (the server stops)."""
        self._last.clear()

    def __len__(self) -> int:
        return len(self._last)


@dataclass(frozen=True)
class _Page:
    key: str  # SHA-256 of the page's secret: what the lock binds
    id: str  # public: shown to every page
    source: str


class _Client:
    def __init__(self, cid: str, source: str, ws: web.WebSocketResponse,
                 session: str | None) -> None:
        self.id = cid
        self.source = source
        self.ws = ws
        self.session = session
        self.page: _Page | None = None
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
    clock : callable, optional
        Monotonic time, s, of the sessions and the lock (tests pass a simulated one).
    """

    def __init__(self, config: HmiConfig, clock=time.monotonic) -> None:
        self.config = config
        r = config.rings
        self.records = SlotRing(name=r["records"])
        self.events = SlotRing(name=r["events"])
        self.inbox = SlotRing(name=r["inbox"])
        self.view = RunView()
        self.alarms = AlarmBook()
        self.lock = ControlLock(config.lease_s, clock)
        self.sessions = Sessions(config.session_idle_s, clock)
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
        app.router.add_post("/api/ack", self.acknowledge)
        app.router.add_get("/api/trace.csv", self.trace_csv)
        app.router.add_get("/api/events.jsonl", self.events_jsonl)
        app.on_startup.append(self._start_poll)
        app.on_shutdown.append(self._close_clients)
        return app

    @web.middleware
    async def _auth(self, request: web.Request, handler):
        via = self._credential(request)
        if via is None:
            return web.Response(status=401, text="401: this HMI needs its access token\n")
        if request.path == "/" and via == "token" and "token" in request.query:
            # as Jupyter: the token in the address becomes a cookie, but a cookie that holds a
            # session value, not the token (browsers send a host's cookies to all its ports)
            resp = web.Response(status=302, headers={"Location": "/"})
            resp.set_cookie(COOKIE, self.sessions.new(), httponly=True, samesite="Strict",
                            secure=self.config.cert_path is not None, path="/")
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

    def _credential(self, request: web.Request) -> str | None:
        """``"token"`` or ``"session"`` for a request that carries a valid one, else ``None``.

        Every header is text of any bytes here (non-UTF-8, control characters): whatever
        cannot be compared is simply no credential.
        """
        token = self.config.token
        try:
            given = request.query.get("token")
            if given is not None and _same(given, token):
                return "token"
            auth = request.headers.get("Authorization", "")
            if auth.startswith("Bearer ") and _same(auth[7:].strip(), token):
                return "token"
            session = request.cookies.get(COOKIE)
        except (ValueError, UnicodeError, KeyError, TypeError):
            return None
        if session and _printable(session) and self.sessions.valid(session):
            return "session"
        return None

    def _page(self, request: web.Request) -> _Page | None:
        """The page that sent ``request`` (its secret in :data:`PAGE_HEADER`), or ``None``.

        Raises
        ------
        aiohttp.web.HTTPBadRequest
            A page header that is not a page secret (32 to 128 letters, digits, '-', '_').
        """
        secret = request.headers.get(PAGE_HEADER)
        if secret is None:
            return None
        return self._page_of(secret, request.remote)

    def _page_of(self, secret, remote) -> _Page:
        if not isinstance(secret, str) or not _SECRET.fullmatch(secret):
            raise web.HTTPBadRequest(text=f"{PAGE_HEADER} must be the page's secret: 32 to 128 "
                                          "letters, digits, '-' or '_'\n")
        key = hashlib.sha256(secret.encode()).hexdigest()
        pid = key[:8]
        return _Page(key, pid, f"browser {pid} at {remote}")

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
        try:
            session = request.cookies.get(COOKIE)
        except (ValueError, UnicodeError, KeyError, TypeError):
            session = None
        client = _Client(cid, f"viewer {cid} at {request.remote}", ws, session)
        self.clients[cid] = client
        await ws.send_str(_dumps(self._hello(client)))
        sender = asyncio.create_task(self._send(client))
        try:
            async for msg in ws:  # the page says which page it is (its secret), once
                if msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
                if msg.type == WSMsgType.TEXT and client.page is None:
                    self._bind_page(client, msg.data, request.remote)
        finally:
            sender.cancel()
            self.clients.pop(cid, None)
        return ws

    def _bind_page(self, client: _Client, text: str, remote) -> None:
        try:
            secret = json.loads(text).get("page")
            page = self._page_of(secret, remote)
        except (ValueError, AttributeError, RecursionError, web.HTTPBadRequest):
            return  # not a page: it watches
        client.page = page
        client.source = page.source
        self.lock.seen(page.key)  # a reloaded page that held the lock is back
        client.offer(_dumps({"type": "page", "page": page.id, "source": page.source,
                             "lock": self.lock.as_dict()}))

    async def lock_action(self, request: web.Request) -> web.Response:
        body = await _json_body(request, self.config.body_timeout_s)
        page = self._page(request)
        if page is None:
            return _error(403, f"the control lock needs the page's own secret ({PAGE_HEADER}): "
                               "open the HMI page")
        take = body.get("take", False)
        if not isinstance(take, bool):
            return _error(400, f"take must be true or false, got {_short(take)}")
        self._expire_lock()
        if take:
            if self.lock.holds(page.key):
                return web.json_response({"lock": self.lock.as_dict()})
            if not self.lock.take(page.key, page.id, page.source):
                return _error(409, f"the control lock is held by {self.lock.holder_source}")
            self._note({"kind": "lock", "detail": f"control lock taken by {page.source}"})
        elif self.lock.release(page.key):
            self._note({"kind": "lock", "detail": f"control lock released by {page.source}"})
        else:
            return web.json_response({"lock": self.lock.as_dict()})
        self._broadcast_lock()
        return web.json_response({"lock": self.lock.as_dict()})

    async def action(self, request: web.Request) -> web.Response:
        body = await _json_body(request, self.config.body_timeout_s)
        name = body.get("action")
        if not isinstance(name, str) or name not in ACTIONS:
            return _error(400, f"action {_short(name)} is not one of {', '.join(ACTIONS)}")
        page = self._page(request)
        source = page.source if page is not None else f"request from {request.remote}"
        self._expire_lock()
        if name in LOCKED_ACTIONS and (page is None or not self.lock.holds(page.key)):
            return _error(409, f"{name} needs the control lock"
                          + (f" (held by {self.lock.holder_source})" if self.lock.holder else "")
                          + ("" if page is not None else f"; a page's secret ({PAGE_HEADER}) "
                             "holds it"))
        refusal = action_refusal(name, self._state())
        if refusal:
            return _error(409, refusal)
        if name in CONFIRMED_ACTIONS and body.get("confirmed") is not True:
            return _error(400, f"{name} needs a confirmation (confirmed: true)")
        act = {"action": name, "source": source}
        if name == "setpoint":
            lo, hi = self.config.setpoint_range_N
            sp = [_number(body.get("inner_N")), _number(body.get("outer_N"))]
            if None in sp:
                return _error(400, "setpoint needs inner_N and outer_N as JSON numbers, N (not "
                                   f"strings or booleans), got {_short(body.get('inner_N'))} "
                                   f"and {_short(body.get('outer_N'))}")
            if not all(np.isfinite(v) and lo <= v <= hi for v in sp):
                shown = [f"{v:.6g}" for v in sp]
                return _error(400, f"set point {shown} N is outside the allowed "
                                   f"[{lo:g}, {hi:g}] N")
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

    async def acknowledge(self, request: web.Request) -> web.Response:
        """Acknowledge alarm ``tag`` (``null`` or absent: every alarm waiting); needs the lock."""
        body = await _json_body(request, self.config.body_timeout_s)
        page = self._page(request)
        tag = body.get("tag")
        if tag is not None and not isinstance(tag, str):
            return _error(400, f"tag must be an alarm's name or null, got {_short(tag)}")
        self._expire_lock()
        held = page is not None and self.lock.holds(page.key)
        source = page.source if page is not None else f"request from {request.remote}"
        res = self.alarms.acknowledge(tag, by=source, wall_time=time.time(), has_lock=held)
        if not res.ok:
            extra = ""
            if not held:
                extra = (f" (held by {self.lock.holder_source})" if self.lock.holder else
                         " (free: take control first)")
            return _error(409, res.detail + extra)
        self._note_alarms(list(self.alarms.journal)[-len(res.tags):])
        return web.json_response({"acknowledged": list(res.tags),
                                  "alarms": self.alarms.as_dict()})

    def _state(self) -> str | None:
        """The supervisor's state in the latest record (``None`` before the first)."""
        rec = self.view.latest
        return None if rec is None else STATES[int(rec[FIELD["state"]])]

    def _note_alarms(self, entries: list[dict]) -> None:
        for e in entries:
            self._note(dict(e))

    def _feed_alarms(self, event: dict) -> None:
        """A transition or a fault from the loop: to the alarm book, its changes noted."""
        wall = event.get("wall_time")
        wall = float(wall) if isinstance(wall, int | float) else time.time()
        if event.get("kind") == "transition":
            self._note_alarms(self.alarms.transition(str(event.get("from")), str(event.get("to")),
                                                     str(event.get("cause", "")), wall))
        elif event.get("kind") == "fault":
            self._note_alarms(self.alarms.fault(str(event.get("fault")),
                                                str(event.get("cause", "")), wall))

    def _expire_lock(self) -> None:
        gone = self.lock.expire()
        if gone is not None:
            self._note({"kind": "lock", "detail": f"control lock released: {gone} unseen for "
                                                  f"{self.lock.lease_s:g} s"})
            self._broadcast_lock()

    # ------------------------------------------------------------------------- live channel
    def _hello(self, client: _Client) -> dict:
        rec = self.view.recent(int(30.0 / self._period_s()))[:: self.config.trace_stride]
        return {
            "type": "hello", "viewer": client.id,
            "info": self.config.info, "setpoint_range_N": self.config.setpoint_range_N,
            "action_states": {k: [s for s in STATES if s in v] for k, v in ACTION_STATES.items()},
            "trace": _trace(rec), "events": list(self.view.events)[-100:],
            **self._snapshot(),
        }

    def _period_s(self) -> float:
        return float(self.config.info.get("period_s") or 0.01)

    def _snapshot(self) -> dict:
        return {
            "now": self.view.now(), "counts": self.view.status_counts,
            "sources": self.view.source_counts, "stats": self._stats or self.view.loop_stats(),
            "rmse_N": self.view.rmse_N(), "engagement": self.view.engagement(),
            "alarms": self.alarms.as_dict(), "lock": self.lock.as_dict(),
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
        if not self.view.add_event(event):
            return  # a repeat of a recent one: counted there, not logged or sent again
        _log.info("%s", event)
        msg = _dumps({"type": "event", "event": event})
        for c in list(self.clients.values()):
            c.offer(msg)

    def _broadcast_lock(self) -> None:
        msg = _dumps({"type": "lock", "lock": self.lock.as_dict(), "clients": len(self.clients)})
        for c in list(self.clients.values()):
            c.offer(msg)

    async def _start_poll(self, app: web.Application) -> None:
        app[POLL] = asyncio.create_task(self._poll())

    async def _close_clients(self, app: web.Application) -> None:
        app[POLL].cancel()
        self.sessions.revoke_all()
        for c in list(self.clients.values()):
            await c.ws.close()

    def _keep_alive(self) -> None:
        """Open live channels keep their sessions and their page's lease; then expiries."""
        for c in list(self.clients.values()):
            self.sessions.touch(c.session)
            if c.page is not None:
                self.lock.seen(c.page.key)
        self._expire_lock()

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
                    event = json.loads(raw.decode())
                except (ValueError, UnicodeDecodeError):
                    continue
                if isinstance(event, dict):
                    self._note(event)
                    self._feed_alarms(event)
            self._keep_alive()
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


def _same(given, secret: str) -> bool:
    """Constant-time comparison of a received text (of any bytes) with a secret."""
    if not isinstance(given, str) or not given:
        return False
    try:
        data = given.encode("utf-8", "surrogateescape")
    except UnicodeError:
        return False
    return hmac.compare_digest(data, secret.encode("utf-8", "surrogateescape"))


def _printable(text: str) -> bool:
    return text.isascii() and text.isprintable()


def _number(value) -> float | None:
    """A JSON number as a float (``None`` for a string, a boolean, null or anything else)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        return float(value)
    except OverflowError:  # an integer of hundreds of digits
        return float("inf") if value > 0 else float("-inf")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _no_constant(name: str):
    raise ValueError(f"{name} is not JSON")


async def _json_body(request: web.Request, timeout_s: float = BODY_TIMEOUT_S) -> dict:
    """The request's body as a JSON object; 400 for anything else, 408 for a late body."""
    try:
        raw = await asyncio.wait_for(request.read(), timeout_s)
    except TimeoutError:
        raise web.HTTPRequestTimeout(text=f"the body did not arrive within {timeout_s:g} s\n") from None
    try:
        body = json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise web.HTTPBadRequest(text="the body must be a JSON object (UTF-8)\n") from None
    if not isinstance(body, dict):
        raise web.HTTPBadRequest(text="the body must be a JSON object\n")
    return body


# ------------------------------------------------------------------------------ serving
class _Refused(asyncio.Protocol):
    """A connection beyond the limit: a 503 answer, then closed."""

    def __init__(self, limit: int) -> None:
        self.limit = limit

    def connection_made(self, transport) -> None:
        text = f"503: this HMI has {self.limit} connections open; try again\n".encode()
        transport.write(b"HTTP/1.1 503 Service Unavailable\r\nConnection: close\r\n"
                        b"Content-Type: text/plain\r\nContent-Length: "
                        + str(len(text)).encode() + b"\r\n\r\n" + text)
        transport.close()


class _Quiet:
    """At most one warning per ``every_s`` for one kind of trouble (a flood logs a count)."""

    def __init__(self, every_s: float = 10.0) -> None:
        self.every_s = every_s
        self._last = -1e9
        self._count = 0

    def warn(self, message: str) -> None:
        self._count += 1
        now = time.monotonic()
        if now - self._last >= self.every_s:
            _log.warning("%s (%d in the last %g s)", message, self._count, self.every_s)
            self._last, self._count = now, 0


class _ClientErrors(logging.Filter):
    """aiohttp logs a malformed request (a client's error, answered 400) with a traceback:
    keep it to one debug line."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if isinstance(exc, HttpProcessingError | ConnectionError | asyncio.CancelledError):
            _log.debug("malformed request refused: %s", exc)
            return False
        return True


_FD_ERRORS = {errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM}


async def serve(config: HmiConfig, ssl_context=None, *, clock=time.monotonic):
    """Bind and serve the HMI of ``config`` in the running event loop.

    At most ``config.max_connections`` connections are open at once (more are answered 503
    and closed at once); a connection that has not sent a request's headers within
    ``config.header_timeout_s`` (or stays idle that long) is closed, as is a TLS handshake that
    takes longer; a refused ``accept()`` (no descriptors left) is one warning per 10 s, not a
    traceback each.

    Returns
    -------
    (HmiServer, aiohttp.web.AppRunner, asyncio.Server, int)
        The application, its runner, the listening server and the bound port.  Stop with
        ``server.close()`` then ``await runner.cleanup()``.
    """
    logging.getLogger("aiohttp.server").addFilter(_ClientErrors())
    hmi = HmiServer(config, clock=clock)
    runner = web.AppRunner(hmi.app(), access_log=None, handle_signals=False,
                           keepalive_timeout=float(config.header_timeout_s))
    await runner.setup()
    web_server = runner.server
    refused = _Quiet()

    def factory():
        if len(web_server.connections) >= config.max_connections:
            refused.warn(f"HMI: refused a connection beyond the {config.max_connections} open")
            return _Refused(config.max_connections)
        return web_server()

    loop = asyncio.get_running_loop()
    accept_failed = _Quiet()
    default = loop.get_exception_handler()

    def on_error(lp, context: dict) -> None:
        exc = context.get("exception")
        if isinstance(exc, OSError) and exc.errno in _FD_ERRORS:
            accept_failed.warn(f"HMI: accept() failed: {exc.strerror or exc} (too many open "
                               "connections or files)")
            return
        if default is not None:
            default(lp, context)
        else:
            lp.default_exception_handler(context)

    loop.set_exception_handler(on_error)
    try:
        srv = await loop.create_server(
            factory, config.host, config.port, ssl=ssl_context, backlog=16,
            ssl_handshake_timeout=float(config.header_timeout_s) if ssl_context else None,
        )
    except BaseException:
        await runner.cleanup()
        raise
    return hmi, runner, srv, int(srv.sockets[0].getsockname()[1])
