"""The real-time loop through OPC UA on loopback: period statistics of ``flexmpc run``.

Starts ``flexmpc serve-twin`` (real-time pace, Basic256Sha256 Sign&Encrypt, user login, bound to
127.0.0.1) and ``flexmpc run`` against it, both as the user would, for ``--duration-s`` of wall
clock at the twin's 10 ms period; prints the run's JSON figures: period p50/p99/max, the share of
missed deadlines, wake-up lateness, compute time per period, the force RMSE and the transitions.
``--insecure`` measures security policy None instead, for the ratio; ``--poll`` reads the forces
with a request each period instead of the subscription.  ``--runs N`` repeats the run against
the same server; the server is pinned to CPU 1 and the client to CPU 0 where the OS allows, both
ask for the best scheduling it grants.  Each run reports its latency budget (wake-up, read,
supervisor and controller, write: p50/p99/max) and the load average before and after, since a
shared machine's load decides these figures.

    python benchmarks/opcua_loop.py [--duration-s 60] [--runs 5] [--model M.npz --controller adaptive]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import select
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = [sys.executable, "-m", "flexmpc.cli"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(proc: subprocess.Popen, text: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited: {proc.stderr.read()}")
        ready, _, _ = select.select([proc.stderr], [], [], 0.5)
        if ready and text in proc.stderr.readline():
            return
    raise RuntimeError("server did not start")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--controller", default="pid")
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--insecure", action="store_true")
    ap.add_argument("--poll", action="store_true")
    ap.add_argument("--runs", type=int, default=1)
    args = ap.parse_args()
    port = _free_port()
    with tempfile.TemporaryDirectory() as tmp:
        pki = Path(tmp) / "pki"
        env = dict(os.environ, FLEXMPC_OPCUA_PASSWORD="loopback-benchmark")
        sec_server: list[str] = ["--insecure"]
        sec_client: list[str] = ["--insecure"]
        if not args.insecure:
            for name in ("server", "client"):
                subprocess.run(CLI + ["certs", "--out", str(pki), "--name", name], check=True,
                               capture_output=True)
            sec_server = ["--cert", str(pki / "server_cert.der"), "--key",
                          str(pki / "server_key.pem"), "--trust", str(pki / "client_cert.der"),
                          "--user", "operator"]
            sec_client = ["--cert", str(pki / "client_cert.der"), "--key",
                          str(pki / "client_key.pem"), "--server-cert",
                          str(pki / "server_cert.der"), "--user", "operator"]
        server = subprocess.Popen(
            CLI + ["serve-twin", "--port", str(port), "--cpu", "1", *sec_server], env=env,
            text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )
        results = []
        try:
            _wait_for(server, "serving the twin")
            for i in range(args.runs):
                out = Path(tmp) / f"run{i}.json"
                cmd = CLI + ["run", "--machine", f"opc.tcp://127.0.0.1:{port}", *sec_client,
                             "--controller", args.controller, "--reference", "constant",
                             "--level-N", "12", "--duration-s", str(args.duration_s),
                             "--cpu", "0", "--json", str(out)]
                if args.poll:
                    cmd.append("--poll")
                if args.model is not None:
                    cmd += ["--model", str(args.model)]
                load0 = os.getloadavg()
                run = subprocess.run(cmd, env=env, capture_output=True, text=True)
                load1 = os.getloadavg()
                if not out.exists():
                    raise RuntimeError(f"flexmpc run failed ({run.returncode}): {run.stderr}")
                summary = json.loads(out.read_text())
                results.append(_row(summary, run.returncode, load0, load1))
                print(json.dumps(results[-1]), flush=True)
        finally:
            server.terminate()
            server.communicate(timeout=30)
    print(json.dumps({
        "benchmark": "opcua_loop",
        "security": "None" if args.insecure else "Basic256Sha256 SignAndEncrypt, user login",
        "reads": "polled" if args.poll else "subscription",
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus": os.cpu_count(),
        "runs": results,
    }, indent=2))


def _row(summary: dict, code: int, load0, load1) -> dict:
    keep = ("controller", "duration_s", "period_ms", "missed_deadline_share", "lateness_ms",
            "compute_ms", "latency_budget_ms", "periods", "missed_deadlines", "skipped_periods",
            "rmse_engaged_N", "rmse_N", "final_state", "fault_counts", "scheduling")
    return {
        "exit_status": code,
        "load_average_before_after": [round(load0[0], 2), round(load1[0], 2)],
        **{k: summary.get(k) for k in keep},
        "transitions": [f"{t['time_s']:.2f} s {t['from']}->{t['to']}: {t['cause']}"
                        for t in summary["transitions"]],
    }


if __name__ == "__main__":
    main()
