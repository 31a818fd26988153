"""Runs always leave a record: a log that survives SIGKILL up to its last second, a JSON on every
exit path (the machine gone for good included) within the run's duration, and a log that never
mixes in the parts of an older run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from tests.runtime.conftest import log_rows_on_disk

from flexmpc.cli import main
from flexmpc.control import ConstantController
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime import RunLogWriter, Runner, SimulatedClock, SimulatedMachine, Supervisor
from flexmpc.runtime.opcua_server import TwinServer
from flexmpc.runtime.runlog import read_run_log, run_log_parts
from flexmpc.runtime.security import ServerSecurity
from flexmpc.sim import ConstantReference


def _env():
    env = dict(os.environ)
    src = os.path.join(os.path.dirname(__file__), "..", "..", "src")
    env["PYTHONPATH"] = os.path.abspath(src) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.wallclock  # a real process, killed on the wall clock while its loop runs
def test_log_survives_sigkill_up_to_its_last_second(tmp_path):
    log, out = tmp_path / "run.parquet", tmp_path / "run.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "flexmpc", "run", "--machine", "twin", "--controller", "pid",
         "--duration-s", "60", "--no-scheduling", "--log", str(log), "--json", str(out)],
        stderr=subprocess.PIPE, text=True, env=_env(),
    )
    try:
        line = ""
        t_end = time.monotonic() + 120
        while "running at" not in line and time.monotonic() < t_end:
            line = proc.stderr.readline()
            assert line or proc.poll() is None, "the run ended before its loop started"
        started = time.monotonic()
        # no fixed wait: kill once the log has at least 1 s (100 periods) of rows on disk
        seen = None
        while time.monotonic() < t_end:
            assert proc.poll() is None, "the run ended before it was killed"
            seen = log_rows_on_disk(log)
            if seen is not None and len(seen) >= 100 and seen["time_s"].iloc[-1] >= 1.0:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
        killed_after_s = time.monotonic() - started
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
        proc.stderr.close()
    assert seen is not None and len(seen) >= 100, "the log had no second of rows within 120 s"
    assert not log.exists(), "a killed run cannot have compacted its log"
    parts = run_log_parts(log)
    assert [p.name for p in parts] == ["run.0.arrows"]
    df = read_run_log(log)
    t = df["time_s"].to_numpy()
    # every row on disk before the kill is still there after it, unchanged
    assert len(df) >= len(seen) >= 100 and t[-1] >= 1.0
    assert df.iloc[: len(seen)].equals(seen)
    # the log holds no period the wall clock has not seen (slack 0.5 s for the parent reading
    # "running at" late; typically the last row is 0.15 s behind the kill)
    assert t[-1] <= killed_after_s + 0.5
    assert np.all(np.diff(t) > 0)
    assert not out.exists()  # SIGKILL leaves no JSON: the log is the record


def test_new_run_log_refuses_old_parts_and_never_reads_another_runs_part(tmp_path):
    def run(path, seconds, rows_per_file=10_000):
        clock = SimulatedClock()
        twin = FlexurePrinterTwin(seed=0)
        sup = Supervisor(ConstantController([4.75, 1.0]), twin.input_limits_V, 0.01)
        log = RunLogWriter(path, rows_per_file=rows_per_file)
        res = Runner(SimulatedMachine(twin, seed=0), sup, ConstantReference(12.0), clock=clock,
                     log=log).run(seconds)
        log.close()
        return res

    first = tmp_path / "a" / "x.parquet"
    run(first, 2.0, rows_per_file=150)
    assert [p.name for p in run_log_parts(first)] == ["x.parquet", "x.1.parquet"]
    # an older log of that name lies there: a new one refuses to start (nothing overwritten)
    with pytest.raises(InputError, match="older run log"):
        RunLogWriter(first)
    # a part of another run beside a log is never read as part of it
    second = tmp_path / "b" / "x.parquet"
    res = run(second, 1.0)
    shutil.copy(first.with_name("x.1.parquet"), second.with_name("x.1.parquet"))
    assert [p.name for p in run_log_parts(second)] == ["x.parquet"]
    assert len(read_run_log(second)) == res.summary["periods"]


@pytest.mark.network
@pytest.mark.wallclock  # a real-time server dies; the run must end within its real duration
def test_server_death_ends_the_run_within_its_duration_with_a_json(tmp_path, port, server_thread):
    twin = FlexurePrinterTwin(seed=0)
    server = TwinServer(twin, port=port, security=ServerSecurity(insecure=True), lock_step=False)
    out, log = tmp_path / "run.json", tmp_path / "run.parquet"
    th = server_thread(server)
    with th:
        killer = threading.Timer(2.0, th.stop)  # the server dies and does not come back
        killer.start()
        t0 = time.monotonic()
        code = main(["run", "--machine", f"opc.tcp://127.0.0.1:{port}", "--insecure",
                     "--controller", "pid", "--no-engage", "--no-scheduling",
                     "--hold-s", "0.5", "--duration-s", "5",
                     "--json", str(out), "--log", str(log)])
        wall = time.monotonic() - t0
        killer.join()
    assert code == 1
    assert wall < 5.0 + 4.0, f"the run went on {wall:.1f} s after a 5 s duration"
    s = json.loads(out.read_text())
    assert s["aborted"] and "connection lost" in s["stop_cause"]
    assert s["final_state"] == "SAFE"
    df = read_run_log(log)
    assert len(df) == s["periods"] == s["log_rows"]
    assert df["state"].iloc[-1] == "SAFE"


# ---------------------------------------- issue 22, D11: a log that fails, fails alone
RUN_ON_TWIN = ["run", "--machine", "twin", "--controller", "constant", "--u-V", "4.75", "1.0",
               "--no-scheduling", "--rmse-from-s", "0"]


@pytest.mark.wallclock  # the refusal must come before the 1 s run would have ended
def test_a_log_name_that_cannot_be_written_is_refused_before_the_run(tmp_path, capsys):
    out = tmp_path / "run.json"
    name = tmp_path / os.fsdecode(b"run-\xff.parquet")  # not UTF-8
    started = time.monotonic()
    rc = main([*RUN_ON_TWIN, "--duration-s", "1", "--log", str(name), "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "--log" in err and "UTF-8" in err and "Traceback" not in err
    assert "running at" not in err and time.monotonic() - started < 30  # before the run
    assert sorted(os.listdir(tmp_path)) == []  # nothing written, no JSON of a run never run


def test_a_directory_planted_at_the_log_during_the_run_fails_the_log_alone(tmp_path, capsys,
                                                                          monkeypatch):
    import flexmpc.runtime.session as session

    log, out = tmp_path / "run.parquet", tmp_path / "run.json"

    class Planted(RunLogWriter):
        """Another process makes a directory at the log's path once the log has started."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            log.mkdir()

    monkeypatch.setattr(session, "RunLogWriter", Planted)
    # in simulated time: the 50 periods are all there, however loaded the machine
    rc = main([*RUN_ON_TWIN, "--simulated-time", "--duration-s", "0.5", "--log", str(log),
               "--json", str(out)])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    summary = json.loads(out.read_text())  # the JSON is written
    assert rc == (1 if summary["aborted"] else rc) and rc in (0, 1), cap.err
    assert not summary["aborted"] and summary["stop_cause"] == "run finished"
    assert summary["periods"] >= 50
    failed = [w for w in summary["warnings"] if w.get("kind") == "run-log"]
    assert len(failed) == 1 and "directory" in failed[0]["message"], summary["warnings"]
    assert "directory" in summary["log_error"]
    assert "warning" in cap.err and "run log" in cap.err
    # the rows are still there, in the stream part the failed compaction left
    assert len(read_run_log(log)) == summary["log_rows"]
