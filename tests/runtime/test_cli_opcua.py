"""``flexmpc certs``, ``flexmpc serve-twin`` and ``flexmpc run`` as a user runs them (subprocesses)."""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time

import numpy as np
import pytest

from flexmpc.runtime.runlog import read_run_log

pytestmark = pytest.mark.network

CLI = [sys.executable, "-m", "flexmpc.cli"]


def _wait_for(proc, text, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    seen = []
    while time.monotonic() < deadline:
        assert proc.poll() is None, "".join(seen) + proc.stderr.read()
        ready, _, _ = select.select([proc.stderr], [], [], 0.5)
        if ready:
            line = proc.stderr.readline()
            seen.append(line)
            if text in line:
                return
    raise AssertionError(f"no {text!r} within {timeout_s} s: {''.join(seen)}")


def test_certs_serve_twin_and_run_close_the_loop_secure(tmp_path, port):
    pki = tmp_path / "pki"
    for name in ("server", "client"):
        r = subprocess.run(CLI + ["certs", "--out", str(pki), "--name", name],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
    assert oct((pki / "client_key.pem").stat().st_mode & 0o777) == "0o600"
    env = dict(os.environ, FLEXMPC_OPCUA_PASSWORD="s3cret")
    server = subprocess.Popen(
        CLI + ["serve-twin", "--port", str(port), "--lock-step", "--cert",
               str(pki / "server_cert.der"), "--key", str(pki / "server_key.pem"), "--trust",
               str(pki / "client_cert.der"), "--user", "operator"],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env,
    )
    try:
        _wait_for(server, "serving the twin")  # printed once the server listens: no wait
        out, log = tmp_path / "run.json", tmp_path / "run.parquet"
        r = subprocess.run(
            CLI + ["run", "--machine", f"opc.tcp://127.0.0.1:{port}", "--cert",
                   str(pki / "client_cert.der"), "--key", str(pki / "client_key.pem"),
                   "--server-cert", str(pki / "server_cert.der"), "--user", "operator",
                   "--controller", "constant", "--u-V", "4.75", "1.0", "--fallback", "none",
                   # a shared 2-core test box stalls processes for tens of ms: tolerate 0.5 s
                   "--hold-s", "0.5",
                   "--duration-s", "2", "--json", str(out), "--log", str(log)],
            capture_output=True, text=True, timeout=90, env=env,
        )
    finally:
        server.terminate()
        server.communicate(timeout=30)
    assert r.returncode == 0, r.stderr
    s = json.loads(out.read_text())
    for key in ("controller", "reference", "duration_s", "mean_force_N", "peak_to_peak_force_N",
                "rmse_N", "period_ms", "missed_deadline_share"):
        assert key in s
    assert set(s["period_ms"]) == {"p50", "p99", "max"}
    assert 0.0 <= s["missed_deadline_share"] <= 1.0
    assert s["final_state"] == "DISARMED" and s["stop_cause"] == "run finished"
    df = read_run_log(log)
    u = df[["u_inner_V", "u_outer_V"]].to_numpy()
    assert np.all(np.isfinite(u)) and np.array_equal(u[-1], [0.0, -2.0])
    assert server.returncode in (0, -15)


def test_run_against_no_machine_fails_with_status_1(port, capsys):
    from flexmpc.cli import main

    rc = main(["run", "--machine", f"opc.tcp://127.0.0.1:{port}", "--insecure", "--controller",
               "constant", "--u-V", "4.75", "1.0", "--fallback", "none", "--duration-s", "1",
               "--timeout-s", "0.5"])
    assert rc == 1  # nothing listens: the connection fails, exit status 1
    assert "run failed" in capsys.readouterr().err
