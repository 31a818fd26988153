"""Fixtures of the HMI tests: a small model, a live `flexmpc hmi --twin`, headless Chromium."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

TOKEN = "hmi-test-token-0123456789"
SRC = str(Path(__file__).resolve().parents[2] / "src")


@pytest.fixture(scope="session")
def hmi_model(small_model_file) -> Path:
    """A small identified model of the twin (tests/conftest.py's, as ``m.npz``)."""
    return small_model_file


class LiveHmi:
    """`flexmpc hmi --twin` in a child process; its address and token."""

    def __init__(self, args: list[str], token: str = TOKEN, timeout_s: float = 120.0) -> None:
        env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
        env["FLEXMPC_HMI_TOKEN"] = token
        self.token = token
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "flexmpc.cli", "hmi", "--twin", "--port", "0", *args],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
        )
        self.lines: list[str] = []
        t_end = time.monotonic() + timeout_s
        self.url = None
        while time.monotonic() < t_end:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            m = re.search(r"HMI at (\S+)", line)
            if m:
                self.url = m.group(1)
                break
        if self.url is None:
            self.stop()
            raise RuntimeError("flexmpc hmi did not start:\n" + "".join(self.lines))
        self.base = self.url.split("/?", 1)[0].rstrip("/")
        if "?token=" not in self.url:  # a token of $FLEXMPC_HMI_TOKEN is not printed
            self.url = f"{self.base}/?token={token}"

    def get(self, path: str, token: str | None = None) -> tuple[int, bytes]:
        req = urllib.request.Request(self.base + path)
        if token:
            req.add_header("Authorization", f"Bearer {token}")
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            with e:
                return e.code, e.read()

    def post(self, path: str, body: dict, token: str | None = TOKEN,
             page: str | None = None) -> tuple[int, dict]:
        """POST ``body``; ``page``: a page's secret (header ``X-HMI-Page``), to act as it."""
        req = urllib.request.Request(self.base + path, data=json.dumps(body).encode(), method="POST")
        req.add_header("Content-Type", "application/json")
        if page is not None:
            req.add_header("X-HMI-Page", page)
        if token:
            req.add_header("Authorization", f"Bearer {token}")
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                return r.status, json.loads(r.read() or b"{}")
        except urllib.error.HTTPError as e:
            with e:
                raw = e.read()
            try:
                return e.code, json.loads(raw)
            except ValueError:
                return e.code, {"text": raw.decode(errors="replace")}

    def state(self) -> dict:
        code, body = self.get("/api/state", TOKEN)
        assert code == 200
        return json.loads(body)

    def events(self) -> list[dict]:
        code, body = self.get("/api/events.jsonl", TOKEN)
        assert code == 200
        return [json.loads(line) for line in body.decode().splitlines() if line]

    def stop(self) -> str:
        """SIGTERM (the run retracts and stops); the output."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                out, _ = self.proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                out, _ = self.proc.communicate()
        else:
            out = self.proc.stdout.read()
            self.proc.stdout.close()
        self.lines.append(out or "")
        return "".join(self.lines)


@pytest.fixture(scope="module")
def live_hmi(hmi_model):
    """A live HMI over the adaptive NN-MPC on the twin (real time, stopped after the module)."""
    hmi = LiveHmi(["--model", str(hmi_model), "--controller", "adaptive", "--duration-s", "300"])
    yield hmi
    hmi.stop()


def chromium_paths() -> tuple[str, str] | None:
    """(browser, driver) executables, or None."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (browser, driver) if browser and driver else None


@pytest.fixture(scope="module")
def browser():
    """A factory of headless Chromium sessions (selenium); skips where there is no Chromium."""
    paths = chromium_paths()
    if paths is None:
        pytest.skip("no headless Chromium here (make browser, or apt-get install chromium "
                    "chromium-driver); the HMI's browser tests need it")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium is not installed (pip install -e '.[test]')")
    drivers, dirs = [], []

    def make(width: int = 1600, height: int = 1400):
        opts = webdriver.ChromeOptions()
        dirs.append(tempfile.mkdtemp(prefix="flexmpc-chromium-"))
        opts.binary_location = paths[0]
        for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync",
                  f"--user-data-dir={dirs[-1]}",
                  f"--window-size={width},{height}"):
            opts.add_argument(a)
        d = webdriver.Chrome(options=opts, service=Service(paths[1]))
        d.set_page_load_timeout(30)
        drivers.append(d)
        return d

    yield make
    for d in drivers:
        d.quit()
    for p in dirs:
        shutil.rmtree(p, ignore_errors=True)
