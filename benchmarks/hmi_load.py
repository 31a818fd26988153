"""The loop with the HMI watched: missed deadlines with and without connected browsers.

Runs ``flexmpc run --machine twin --hmi 127.0.0.1:0`` (real time, 10 ms; armed at its start, as
``run`` is: ``flexmpc hmi --twin`` would wait disarmed for an operator) for ``--duration-s`` under
each condition, one after the other, and reads its JSON summary:

Runs with pages last until the pages (started after the loop) have been watched for
``--duration-s`` - 25 s, then stop on SIGTERM; the others run ``--duration-s``.

* ``no-hmi``: ``flexmpc run --machine twin`` with the same controller, no HMI at all;
* ``hmi-0``: the HMI served, no page open;
* ``hmi-ws-N``: N WebSocket clients (Python, no rendering): the server's own cost;
* ``hmi-chromium-N``: N headless Chromium pages (rendering the charts on this same machine);
* ``hmi-chromium-nice-N``: the same with Chromium at nice 19 (as a browser on the controller's
  own computer should run).

For the Chromium pages it also counts the updates each page received per second (in the page, by
JS) and the CPU time of Chromium and of the HMI process.  On a shared, noisy machine compare the
conditions of one run with each other, not with another run.

    python benchmarks/hmi_load.py --model M.npz [--duration-s 45] [--pages 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

CLI = [sys.executable, "-m", "flexmpc.cli"]
TOKEN = "benchmark-token-0123456789"


def _start(args, duration_s):
    """Start the command; ``duration_s`` None: until SIGTERM."""
    env = dict(os.environ, FLEXMPC_HMI_TOKEN=TOKEN)
    tmp = tempfile.mkdtemp(prefix="flexmpc-hmi-bench-")
    out = Path(tmp) / "run.json"
    proc = subprocess.Popen(
        CLI + args + (["--duration-s", str(duration_s)] if duration_s else []) + ["--json", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
    )
    url = None
    lines = []
    if "--hmi" in args:
        while True:
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError("flexmpc hmi did not start:\n" + "".join(lines))
            lines.append(line)
            m = re.search(r"HMI at (\S+)", line)
            if m:
                url = m.group(1)
                if "?token=" not in url:  # a token of $FLEXMPC_HMI_TOKEN is not printed
                    url = url.rstrip("/") + f"/?token={TOKEN}"
                break
    drain = threading.Thread(target=proc.stdout.read, daemon=True)
    drain.start()
    return proc, url, out


def _hmi_child(proc) -> psutil.Process | None:
    for c in psutil.Process(proc.pid).children(recursive=True):
        if "spawn_main" in " ".join(c.cmdline()):
            return c
    return None


def _cpu_s(procs) -> float:
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.Error:
            pass
    return total


def _summary(out: Path) -> dict:
    s = json.loads(out.read_text())
    return {k: s[k] for k in ("periods", "missed_deadlines", "skipped_periods",
                              "missed_deadline_share", "period_ms", "compute_ms", "final_state")}


def run_ws(url: str, n: int, seconds: float, child) -> tuple[list[float], float]:
    import aiohttp

    base = url.split("/?", 1)[0]

    async def one():
        async with aiohttp.ClientSession() as s, s.ws_connect(
                base + "/ws", headers={"Authorization": f"Bearer {TOKEN}"}) as ws:
            frames, t0 = 0, time.monotonic()
            while time.monotonic() - t0 < seconds:
                m = await ws.receive(timeout=10)
                frames += '"type":"frame"' in m.data
            return frames / seconds

    async def all_():
        return await asyncio.gather(*[one() for _ in range(n)])

    c0 = _cpu_s([child])
    rates = asyncio.run(all_())
    return rates, (_cpu_s([child]) - c0) / seconds


def run_chromium(url: str, n: int, seconds: float, child, nice: int = 0):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    drivers, dirs = [], []
    try:
        for _ in range(n):
            opts = webdriver.ChromeOptions()
            dirs.append(tempfile.mkdtemp(prefix="flexmpc-chromium-"))
            opts.binary_location = shutil.which("chromium")
            for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                      "--no-first-run", "--disable-background-networking",
                      "--disable-component-update", "--disable-sync",
                      f"--user-data-dir={dirs[-1]}", "--window-size=1600,1000"):
                opts.add_argument(a)
            kw = {"popen_kw": {"preexec_fn": lambda: os.nice(nice)}} if nice else {}
            d = webdriver.Chrome(options=opts, service=Service(shutil.which("chromedriver"), **kw))
            d.get(url)
            drivers.append(d)
        time.sleep(3.0)
        procs = []
        for d in drivers:
            procs += psutil.Process(d.service.process.pid).children(recursive=True)
        c0, h0 = _cpu_s(procs), _cpu_s([child])
        u0 = [d.execute_script("return window.hmi.updates") for d in drivers]
        time.sleep(seconds)
        u1 = [d.execute_script("return window.hmi.updates") for d in drivers]
        cpu, hcpu = (_cpu_s(procs) - c0) / seconds, (_cpu_s([child]) - h0) / seconds
        return [(b - a) / seconds for a, b in zip(u0, u1, strict=True)], cpu, hcpu
    finally:
        for d in drivers:
            d.quit()
        for p in dirs:
            shutil.rmtree(p, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--controller", default="adaptive")
    ap.add_argument("--duration-s", type=float, default=45.0)
    ap.add_argument("--pages", type=int, default=5)
    ap.add_argument("--conditions", default="no-hmi,hmi-0,hmi-ws,hmi-chromium,hmi-chromium-nice")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    D = a.duration_s
    results = {}
    for cond in a.conditions.split(","):
        common = ["--model", a.model, "--controller", a.controller]
        watched = cond.startswith(("hmi-ws", "hmi-chromium"))
        if cond == "no-hmi":
            proc, url, out = _start(["run", "--machine", "twin", *common], D)
        else:  # with pages: until the pages have been watched, then SIGTERM
            proc, url, out = _start(["run", "--machine", "twin", "--hmi", "127.0.0.1:0", *common],
                                    None if watched else D)
        row = {}
        t_watch = max(5.0, D - 25.0)
        if cond in ("hmi-ws", "hmi-chromium", "hmi-chromium-nice"):
            time.sleep(2.0)
            child = _hmi_child(proc)
            row["pages"] = a.pages
            if cond == "hmi-ws":
                rates, hcpu = run_ws(url, a.pages, t_watch, child)
            else:
                rates, cpu, hcpu = run_chromium(url, a.pages, t_watch, child,
                                                nice=19 if cond.endswith("nice") else 0)
                row["chromium_cpu_share"] = round(cpu, 3)
            row["updates_per_s"] = [round(r, 1) for r in rates]
            row["hmi_process_cpu_share"] = round(hcpu, 3)
            row["run_alive_while_watched"] = proc.poll() is None
            proc.terminate()  # the run lifts off and writes its JSON
        try:
            proc.wait(timeout=D + 120)
        finally:
            if proc.poll() is None:  # never leave a real-time loop behind
                proc.kill()
                proc.wait(10)
        row.update(_summary(out))
        results[cond + (f"-{a.pages}" if cond.startswith(("hmi-ws", "hmi-chromium")) else "")] = row
        print(cond, json.dumps(row), flush=True)
    print("\n| condition | periods | missed + skipped | share | period p99, ms | updates/s per page |")
    print("|---|---|---|---|---|---|")
    for k, r in results.items():
        ups = r.get("updates_per_s")
        print(f"| {k} | {r['periods']} | {r['missed_deadlines'] + r['skipped_periods']} | "
              f"{100 * r['missed_deadline_share']:.3f} % | {r['period_ms']['p99']:.2f} | "
              f"{'-' if not ups else f'{min(ups)} to {max(ups)}'} |")
    if a.json:
        a.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
