"""docs/tuning-your-machine.md runs as written: every ``sh`` block, in order, against the twin.

The commands are read from the page's fenced blocks, so the page and this test cannot drift.
Each is run by ``bash`` in one scratch directory, ``flexmpc`` and ``python`` being this
interpreter; ``export`` lines carry into the later commands; a command ending in ``&`` is a
server, started and waited for on its port; a ``toml`` block whose first line is ``# NAME`` is
written to the file NAME.  A command is expected to exit with 0, or with N where its line ends
in ``# exits with status N``.  The only changes are the shortenings of :data:`QUICK` (each must
apply, so a page that drops its command fails here too) and the two ports.
"""

from __future__ import annotations

import functools
import json
import os
import re
import shlex
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import wait_until

pytestmark = pytest.mark.network

PAGE = Path(__file__).resolve().parents[2] / "docs" / "tuning-your-machine.md"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```$", re.M | re.S)
EXPECT = re.compile(r"\s+#\s*exits with status (\d+)\s*$")
#: The ports of the page, replaced by free ones.
PAGE_PORTS = ("4840", "4841")


@dataclass(frozen=True)
class Shortening:
    """One change to the page's commands for the test: in every command matching ``where``,
    ``pattern`` becomes ``replacement``; it must apply to at least one command."""

    why: str
    where: str
    pattern: str
    replacement: str


QUICK = (
    Shortening("the twin steps once per command: the rehearsal runs as fast as the link",
               r"^flexmpc serve-twin ", r"^flexmpc serve-twin ", "flexmpc serve-twin --lock-step "),
    Shortening("2,000 samples instead of the paper's 50,000", r"^flexmpc identify ",
               r"--samples 50000", "--samples 2000"),
    Shortening("one short fit", r"^flexmpc identify ", r"$",
               " --restarts 1 --max-iter 50 --no-progress"),
    Shortening("three evaluations of one short run", r"^flexmpc tune-pid ", r"$",
               " --max-evaluations 3 --seeds 0 --references step --duration-s 2"),
    Shortening("6 s on the machine", r"^flexmpc run ", r"--duration-s 600", "--duration-s 6"),
    Shortening("3 s on the embedded twin", r"^flexmpc run ", r"--duration-s 60\b",
               "--duration-s 3"),
)


def page_steps(text: str) -> list[tuple[str, str]]:
    """The page's steps in order: ``("sh", command)`` with its continuation lines joined (as
    bash joins them), and ``("file", toml_block)``."""
    steps = []
    for lang, body in FENCE.findall(text):
        if lang == "toml":
            steps.append(("file", body))
        elif lang == "sh":
            joined = re.sub(r"\\\n", "", body)
            steps += [("sh", line.strip()) for line in joined.splitlines()
                      if line.strip() and not line.strip().startswith("#")]
    return steps


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int, proc: subprocess.Popen, log: Path) -> bool:
    """Whether the server ``proc`` accepts connections on ``port`` (fails if it exited)."""
    if proc.poll() is not None:
        pytest.fail(f"the server exited with {proc.returncode}:\n{log.read_text()}")
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def test_the_page_has_the_steps_of_a_tuning():
    commands = [c for kind, c in page_steps(PAGE.read_text()) if kind == "sh"]
    verbs = [c.split()[1] for c in commands if c.startswith("flexmpc ")]
    order = ["tare", "identify", "tune-pid", "run"]
    assert [v for v in verbs if v in order][:1] == ["tare"]
    positions = [verbs.index(v) for v in order]
    assert positions == sorted(positions), verbs
    assert any("--machine opc.tcp://" in c and c.startswith("flexmpc identify") for c in commands)
    assert any(c.startswith("flexmpc identify --data") and ".csv" in c for c in commands)
    assert any(EXPECT.search(c) for c in commands)  # the delay watch's refusal is rehearsed


def test_the_guide_runs_in_order(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, argv in (("flexmpc", f'"{sys.executable}" -m flexmpc'),
                       ("python", f'"{sys.executable}"')):
        shim = bin_dir / name
        shim.write_text(f'#!/bin/sh\nexec {argv} "$@"\n')
        shim.chmod(0o755)
    work = tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}"}
    ports = {p: str(_free_port()) for p in PAGE_PORTS}
    used = dict.fromkeys(range(len(QUICK)), 0)
    servers: list[subprocess.Popen] = []
    timings = []
    t_all = time.monotonic()
    try:
        for kind, step in page_steps(PAGE.read_text()):
            if kind == "file":
                name = step.splitlines()[0].removeprefix("#").strip()
                assert re.fullmatch(r"[\w.-]+\.toml", name), f"toml block without a name: {step!r}"
                (work / name).write_text(step)
                continue
            m = EXPECT.search(step)
            expected = int(m[1]) if m else 0
            command = EXPECT.sub("", step)
            for page_port, port in ports.items():
                command = command.replace(page_port, port)
            for i, q in enumerate(QUICK):
                if re.search(q.where, command):
                    command, n = re.subn(q.pattern, q.replacement, command, count=1)
                    used[i] += n
            if command.startswith("export "):
                name, _, value = command.removeprefix("export ").partition("=")
                env[name] = shlex.split(value)[0]
                continue
            t0 = time.monotonic()
            if command.endswith("&"):
                command = command[:-1].strip()
                log = tmp_path / f"server{len(servers)}.log"
                with log.open("w") as fh:
                    proc = subprocess.Popen(["bash", "-c", f"exec {command}"], cwd=work,
                                            env=env, stdout=fh, stderr=subprocess.STDOUT)
                servers.append(proc)
                port = int(re.search(r"--port (\d+)", command)[1])
                wait_until(functools.partial(_listening, port, proc, log),
                           f"the server of {command!r}", timeout_s=60.0, every_s=0.2)
            else:
                res = subprocess.run(["bash", "-c", command], cwd=work, env=env,
                                     capture_output=True, text=True, timeout=300)
                assert res.returncode == expected, (
                    f"{command}\nexited with {res.returncode}, expected {expected}:\n"
                    f"{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
            timings.append((time.monotonic() - t0, command))
    finally:
        for proc in servers:
            proc.terminate()
        for proc in servers:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    print(f"\nthe guide in {time.monotonic() - t_all:.1f} s:")
    for dt, command in timings:
        print(f"  {dt:6.1f} s  {command[:100]}")
    unused = [QUICK[i].why for i, n in used.items() if n == 0]
    assert not unused, f"shortenings that no longer apply to the page: {unused}"

    # what the page says the steps leave behind
    tare = json.loads((work / "tare.json").read_text())
    assert len(tare["offsets_N"]) == 2
    assert (work / "m.data.parquet").is_file() and (work / "model.npz").is_file()
    run = json.loads((work / "run.json").read_text())
    assert run["outcome"]["exit_status"] == 0 and run["final_state"] == "DISARMED", run["outcome"]
    assert max(run["rmse_engaged_N"]) < 0.075
    late = json.loads((work / "late.json").read_text())
    assert late["final_state"] == "SAFE"
    assert "delay is 2 period(s)" in late["stop_cause"] and "designed for 1" in late["stop_cause"]
