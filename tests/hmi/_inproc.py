"""An HMI server in this process (its own event loop in a thread) over fresh rings, with a
simulated clock for its sessions and its lock; raw HTTP over sockets to reach it as an attacker
would (any bytes in any header)."""

from __future__ import annotations

import asyncio
import json
import socket
import threading

from flexmpc.hmi.link import HmiLink
from flexmpc.hmi.server import HmiConfig, serve

TOKEN = "inproc-token-0123456789abcdef"
SECRET_A = "a" * 40
SECRET_B = "b" * 40


class FakeClock:
    """Monotonic time that moves only when told."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


class InProc:
    """A served HMI over its own rings (or ``link``'s), on a free port (``port``); ``close()``
    stops it."""

    def __init__(self, link: HmiLink | None = None, info: dict | None = None, **config) -> None:
        self.link = link or HmiLink((5.0, 20.0))
        self.clock = FakeClock()
        config.setdefault("port", 0)  # any free port: never another run's (or test's) 8050
        self.closed = False
        self.config = HmiConfig(token=TOKEN, rings=self.link.names, setpoint_range_N=[5.0, 20.0],
                                info=info or {"period_s": 0.01}, **config)
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.server, self.runner, self.listener, self.port = self.run(
            serve(self.config, clock=self.clock))

    def run(self, coro, timeout_s: float = 30.0):
        """Run ``coro`` in the server's loop; its result."""
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def close(self, unlink: bool = True) -> None:
        """Stop serving (the pages lose their link); free the rings unless ``unlink`` is false."""
        async def stop():
            self.listener.close()
            await self.runner.cleanup()

        self.closed = True
        self.run(stop())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)
        self.loop.close()
        if unlink:
            self.link.unlink()

    # ------------------------------------------------------------------------- raw HTTP
    def raw(self, data: bytes, timeout_s: float = 10.0) -> tuple[int, dict, bytes]:
        """Send ``data`` as it is; (status, headers, body) of the answer (status 0: none)."""
        with socket.create_connection(("127.0.0.1", self.port), timeout=timeout_s) as s:
            s.sendall(data)
            chunks = []
            while True:
                try:
                    c = s.recv(65536)
                except (ConnectionResetError, TimeoutError):
                    break
                if not c:
                    break
                chunks.append(c)
        return parse_response(b"".join(chunks))

    def request(self, method: str, path: str, body=None, headers: dict | None = None,
                token: str | None = TOKEN, page: str | None = None) -> tuple[int, dict, bytes]:
        """One request (``Connection: close``); ``body`` a dict (JSON) or bytes."""
        hs = {"Host": f"127.0.0.1:{self.port}", "Connection": "close"}
        if token is not None:
            hs["Authorization"] = f"Bearer {token}"
        if page is not None:
            hs["X-HMI-Page"] = page
        if isinstance(body, dict | list):
            body = json.dumps(body).encode()
        if body is not None:
            hs["Content-Type"] = "application/json"
            hs["Content-Length"] = str(len(body))
        hs.update(headers or {})
        head = f"{method} {path} HTTP/1.1\r\n".encode()
        for k, v in hs.items():
            head += k.encode() + b": " + (v if isinstance(v, bytes) else v.encode()) + b"\r\n"
        return self.raw(head + b"\r\n" + (body or b""))

    def post(self, path: str, body, **kw) -> tuple[int, dict]:
        code, _, raw = self.request("POST", path, body, **kw)
        try:
            return code, json.loads(raw or b"{}")
        except ValueError:
            return code, {"text": raw.decode(errors="replace")}

    def events(self) -> list[dict]:
        return list(self.server.view.events)


def parse_response(data: bytes) -> tuple[int, dict, bytes]:
    if not data.startswith(b"HTTP/"):
        return 0, {}, data
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers: dict = {}
    for line in lines[1:]:
        k, _, v = line.partition(":")
        headers.setdefault(k.strip().lower(), []).append(v.strip())
    return status, headers, body
