"""Two candidate web servers for the HMI, the same job: push a frame 20 times a second to N pages.

Candidates: aiohttp (one package: server, WebSocket, TLS) and Starlette on uvicorn (with the
``websockets`` protocol).  Each serves a WebSocket that sends the same JSON frame (the size of an
HMI frame) at 20 Hz to N clients for ``--seconds``, in a process of its own; measured: the
frames each client received per second, the server's CPU share and resident memory, its import
time, and the installed size of the packages it needs beyond the standard library.

    python benchmarks/hmi_servers.py [--clients 10] [--seconds 20]
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.metadata as md
import json
import socket
import subprocess
import sys
import time

import psutil

FRAME = json.dumps({"type": "frame", "trace": {k: [12.3456] * 10 for k in "abcdefg"},
                    "now": {f"f{i}": 1.2345 for i in range(16)}, "counts": {"ok": 1}})

AIOHTTP = r'''
import asyncio, sys
from aiohttp import web
FRAME = sys.argv[2]
clients = set()
async def ws(request):
    w = web.WebSocketResponse(); await w.prepare(request); clients.add(w)
    try:
        async for _ in w: pass
    finally:
        clients.discard(w)
    return w
async def push(app):
    async def loop():
        while True:
            for c in list(clients):
                await c.send_str(FRAME)
            await asyncio.sleep(0.05)
    app["t"] = asyncio.create_task(loop())
app = web.Application(); app.router.add_get("/ws", ws); app.on_startup.append(push)
web.run_app(app, host="127.0.0.1", port=int(sys.argv[1]), print=None, access_log=None)
'''

STARLETTE = r'''
import asyncio, sys
import uvicorn
from starlette.applications import Starlette
from starlette.routing import WebSocketRoute
FRAME = sys.argv[2]
clients = set()
async def ws(w):
    await w.accept(); clients.add(w)
    try:
        while True:
            await w.receive_text()
    except Exception:
        pass
    finally:
        clients.discard(w)
async def loop():
    while True:
        for c in list(clients):
            await c.send_text(FRAME)
        await asyncio.sleep(0.05)
async def lifespan(app):
    t = asyncio.create_task(loop()); yield; t.cancel()
app = Starlette(routes=[WebSocketRoute("/ws", ws)], lifespan=lifespan)
uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[1]), log_level="warning", ws="websockets")
'''

CANDIDATES = {
    "aiohttp": (AIOHTTP, ["aiohttp"], "import aiohttp.web"),
    "starlette+uvicorn": (STARLETTE, ["starlette", "uvicorn", "websockets"],
                          "import starlette.applications, uvicorn, websockets"),
}


def _closure(names: list[str]) -> set[str]:
    """The distributions ``names`` need (their required dependencies, recursively)."""
    seen: set[str] = set()
    todo = list(names)
    while todo:
        n = todo.pop().lower().replace("_", "-")
        if n in seen:
            continue
        try:
            dist = md.distribution(n)
        except md.PackageNotFoundError:
            continue
        seen.add(n)
        for req in dist.requires or []:
            if "extra ==" in req:
                continue
            todo.append(req.split(";")[0].split("[")[0].split(" ")[0].split(">")[0]
                        .split("<")[0].split("=")[0].split("!")[0].split("~")[0].strip())
    return seen


def _size_kB(dists: set[str]) -> float:
    total = 0
    for n in dists:
        for f in md.distribution(n).files or []:
            try:
                total += f.locate().stat().st_size
            except OSError:
                pass
    return total / 1024


def _import_ms(stmt: str) -> float:
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", stmt], check=True)
        best = min(best, time.perf_counter() - t0)
    base = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        base = min(base, time.perf_counter() - t0)
    return 1e3 * (best - base)


async def _clients(port: int, n: int, seconds: float) -> list[float]:
    import aiohttp

    async def one():
        async with aiohttp.ClientSession() as s, s.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
            got, t0 = 0, time.monotonic()
            while time.monotonic() - t0 < seconds:
                await ws.receive(timeout=10)
                got += 1
            return got / seconds

    return await asyncio.gather(*[one() for _ in range(n)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=20.0)
    a = ap.parse_args()
    rows = {}
    for name, (code, pkgs, stmt) in CANDIDATES.items():
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        proc = subprocess.Popen([sys.executable, "-c", code, str(port), FRAME])
        try:
            time.sleep(3.0)
            p = psutil.Process(proc.pid)
            c0 = sum(p.cpu_times()[:2])
            rates = asyncio.run(_clients(port, a.clients, a.seconds))
            cpu = (sum(p.cpu_times()[:2]) - c0) / a.seconds
            rss = p.memory_info().rss / 2**20
        finally:
            proc.terminate()
            proc.wait(10)
        dists = _closure(pkgs)
        rows[name] = {
            "frames_per_s_per_client": [round(min(rates), 1), round(max(rates), 1)],
            "server_cpu_share": round(cpu, 3), "rss_MiB": round(rss, 1),
            "import_ms": round(_import_ms(stmt)), "packages": sorted(dists),
            "installed_kB": round(_size_kB(dists)),
        }
        print(name, json.dumps(rows[name]), flush=True)
    print(f"\n{a.clients} clients, 20 frames/s, {len(FRAME)} bytes a frame, {a.seconds:g} s each\n")
    print("| server | frames/s per client | server CPU | RSS, MiB | import, ms | packages | installed, kB |")
    print("|---|---|---|---|---|---|---|")
    for k, r in rows.items():
        print(f"| {k} | {r['frames_per_s_per_client'][0]} to {r['frames_per_s_per_client'][1]} | "
              f"{100 * r['server_cpu_share']:.1f} % | {r['rss_MiB']} | {r['import_ms']} | "
              f"{len(r['packages'])} | {r['installed_kB']} |")


if __name__ == "__main__":
    main()
