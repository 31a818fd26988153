"""The loop: deadlines, statistics, the run log, a clean stop (also on SIGTERM in a subprocess)."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from tests.conftest import wait_until
from tests.runtime.conftest import log_rows_on_disk

from flexmpc.control import ConstantController
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime import (
    RunLogWriter,
    Runner,
    SimulatedClock,
    SimulatedMachine,
    Supervisor,
    WallClock,
    read_run_log,
)
from flexmpc.runtime.faults import RecordingMachine
from flexmpc.runtime.runlog import run_log_parts
from flexmpc.sim import ConstantReference

U0 = np.array([4.75, 1.0])
RETRACT = np.array([0.0, -2.0])


def _setup(clock=None):
    twin = FlexurePrinterTwin(seed=0)
    rec = RecordingMachine(SimulatedMachine(twin, seed=0), timer=(clock or WallClock()).now)
    sup = Supervisor(ConstantController(U0), twin.input_limits_V, 0.01)
    return rec, sup


@pytest.mark.wallclock  # measures the wall clock's own period and drift
def test_wall_clock_loop_keeps_the_period(check_commands):
    rec, sup = _setup()
    res = Runner(rec, sup, ConstantReference(12.0), clock=WallClock()).run(0.5)
    s = res.summary
    check_commands(rec.commands_V)
    assert s["periods"] - s["liftoff_periods"] + s["skipped_periods"] == 50
    assert 9.0 < s["period_ms"]["p50"] < 11.0
    # absolute deadlines: the writes keep the 10 ms grid on average (no drift)
    t = np.asarray(rec.write_times_s[: s["periods"]])
    assert abs((t[-1] - t[0]) / (len(t) - 1 + s["skipped_periods"]) - 0.01) < 0.002
    assert set(s) >= {"duration_s", "mean_force_N", "peak_to_peak_force_N", "rmse_N", "period_ms",
                      "missed_deadline_share"}


def test_stop_request_ramps_and_writes_retract_last(check_commands):
    clock = SimulatedClock()
    rec, sup = _setup(clock)
    runner = Runner(rec, sup, ConstantReference(12.0), clock=clock)
    runner.on_period = lambda r, t: r.request_stop("test stop") if t >= 0.5 else None
    res = runner.run(5.0)
    check_commands(rec.commands_V)
    assert res.summary["stop_cause"] == "test stop"
    assert res.summary["periods"] - res.summary["liftoff_periods"] == 51
    assert np.array_equal(rec.commands_V[-1], RETRACT)
    assert res.transitions[-1].cause == "test stop"


def test_run_log_is_rotated_and_complete(tmp_path):
    clock = SimulatedClock()
    rec, sup = _setup(clock)
    log = RunLogWriter(tmp_path / "run.parquet", rows_per_file=120, batch_rows=50)
    Runner(rec, sup, ConstantReference(12.0), clock=clock, log=log).run(3.0)
    log.close()
    parts = run_log_parts(tmp_path / "run.parquet")
    assert [p.name for p in parts][:3] == ["run.parquet", "run.1.parquet", "run.2.parquet"]
    df = read_run_log(tmp_path / "run.parquet")
    assert len(df) == log.written_rows and log.dropped_rows == 0
    assert len(df) >= 300
    assert list(df.columns[:5]) == ["time_s", "u_inner_V", "u_outer_V", "force_inner_N", "force_outer_N"]
    assert np.all(np.diff(df["time_s"].to_numpy()) > 0)
    assert not list(tmp_path.glob(".*.tmp")), "a temporary part was left behind"
    assert df["transition"].iloc[0] == "SAFE->RUNNING: run started"


def test_slow_disk_never_blocks_the_loop(tmp_path, monkeypatch):
    """The writer is held in its first write for the whole run (a disk that never answers):
    the loop, in simulated time, runs to its end all the same and drops what the queue cannot
    hold. A loop that waited for the disk would never end while the write is held."""
    real = RunLogWriter._write
    entered, loop_done = threading.Event(), threading.Event()
    held = []  # the first write's wait: True when the end of the run let it go

    def stuck(*a, **k):
        if not held:  # the first write waits for the end of the run
            entered.set()
            held.append(loop_done.wait(60))
        return real(*a, **k)

    monkeypatch.setattr(RunLogWriter, "_write", staticmethod(stuck))
    clock = SimulatedClock()
    rec, sup = _setup(clock)
    log = RunLogWriter(tmp_path / "run.parquet", batch_rows=10, queue_rows=50)

    def writer_stuck_early(runner, t_s):
        if t_s >= 0.2 and not entered.is_set():  # a full batch is queued: the writer is in it
            assert entered.wait(60), "the writer never started its first write"

    runner = Runner(rec, sup, ConstantReference(12.0), clock=clock, log=log,
                    on_period=writer_stuck_early)
    try:
        res = runner.run(5.0)
    finally:
        loop_done.set()  # the run is over: let the held write go
    assert res.summary["periods"] >= 500
    assert log.dropped_rows > 0
    log.close()
    assert held == [True], "the held write was let go by its timeout, not by the end of the run"
    assert log.written_rows + log.dropped_rows >= 500


def test_run_log_refuses_a_wrong_suffix(tmp_path):
    with pytest.raises(InputError, match="must end in .parquet"):
        RunLogWriter(tmp_path / "run.csv")


def test_sigterm_stops_cleanly_with_retract_last(tmp_path):
    """``flexmpc run --machine twin`` in a subprocess; SIGTERM; retract is the last command."""
    out, log = tmp_path / "run.json", tmp_path / "run.parquet"
    cmd = [sys.executable, "-m", "flexmpc.cli", "run", "--machine", "twin", "--controller",
           "constant", "--u-V", "4.75", "1.0", "--fallback", "none", "--json", str(out),
           "--log", str(log)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        line = ""
        while "running at" not in line:
            ready, _, _ = select.select([proc.stderr], [], [], 1.0)
            assert time.monotonic() < deadline, "the run did not start"
            assert proc.poll() is None, proc.communicate()
            if ready:
                line = proc.stderr.readline()
        # stopped mid-run: once the loop's first rows are on disk (no fixed wait)
        wait_until(lambda: log_rows_on_disk(log) is not None and proc.poll() is None,
                   "the run's first rows on disk", timeout_s=60.0, every_s=0.05)
        assert proc.poll() is None, "the run ended before it was stopped"
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    summary = json.loads(out.read_text())
    assert summary["stop_cause"] == "signal SIGTERM"
    assert summary["transitions"][-1]["to"] == "DISARMED" == summary["final_state"]
    assert len(read_run_log(log)) == summary["periods"] == summary["log_rows"]
    df = read_run_log(log)
    u = df[["u_inner_V", "u_outer_V"]].to_numpy()
    assert np.all(np.isfinite(u))
    assert np.array_equal(u[-1], RETRACT)
    assert np.abs(np.diff(u, axis=0)).max() <= 0.5 + 1e-9
    assert os.path.getsize(log) > 0


def test_run_leaves_the_process_scheduling_as_it_found_it(tmp_path):
    """flexmpc run asks for real-time scheduling for the loop only: a caller in the same process
    (a test, a notebook) gets its policy, priority and affinity back on every thread."""
    from flexmpc.cli import main

    def policies():
        return {(os.sched_getscheduler(int(t)), os.getpriority(os.PRIO_PROCESS, int(t)))
                for t in os.listdir("/proc/self/task")}

    before, aff = policies(), os.sched_getaffinity(0)
    out = tmp_path / "run.json"
    assert main(["run", "--machine", "twin", "--controller", "pid", "--duration-s", "0.3",
                 "--cpu", "0", "--json", str(out)]) == 0
    assert policies() <= before and os.sched_getaffinity(0) == aff
    assert "policy" in json.loads(out.read_text())["scheduling"]
