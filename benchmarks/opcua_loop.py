"""The real-time loop through OPC UA on loopback: period statistics of ``flexmpc run``.

Starts ``flexmpc serve-twin`` (real-time pace, Basic256Sha256 Sign&Encrypt, user login, bound to
127.0.0.1) and ``flexmpc run`` against it, both as the user would, for ``--duration-s`` of wall
clock at the twin's 10 ms period; prints the run's JSON figures: period p50/p99/max, the share of
missed deadlines, wake-up lateness, compute time per period, the force RMSE and the transitions.
``--insecure`` measures security policy None instead, for the ratio.

    python benchmarks/opcua_loop.py [--duration-s 60] [--model M.npz --controller adaptive]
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
            CLI + ["serve-twin", "--port", str(port), *sec_server], env=env, text=True,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )
        try:
            _wait_for(server, "serving the twin")
            out = Path(tmp) / "run.json"
            cmd = CLI + ["run", "--machine", f"opc.tcp://127.0.0.1:{port}", *sec_client,
                         "--controller", args.controller, "--reference", "constant",
                         "--level-N", "12", "--duration-s", str(args.duration_s), "--json", str(out)]
            if args.model is not None:
                cmd += ["--model", str(args.model)]
            run = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if not out.exists():
                raise RuntimeError(f"flexmpc run failed ({run.returncode}): {run.stderr}")
            summary = json.loads(out.read_text())
        finally:
            server.terminate()
            server.communicate(timeout=30)
    keep = ("controller", "duration_s", "period_ms", "missed_deadline_share", "lateness_ms",
            "compute_ms", "periods", "missed_deadlines", "skipped_periods", "mean_force_N",
            "rmse_N", "settle_s", "rmse_settled_N", "final_state", "fault_counts")
    print(json.dumps({
        "benchmark": "opcua_loop",
        "security": "None" if args.insecure else "Basic256Sha256 SignAndEncrypt, user login",
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus": os.cpu_count(),
        "exit_status": run.returncode,
        **{k: summary[k] for k in keep},
        "transitions": [f"{t['time_s']:.2f} s {t['from']}->{t['to']}: {t['cause']}"
                        for t in summary["transitions"]],
    }, indent=2))


if __name__ == "__main__":
    main()
