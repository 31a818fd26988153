"""The real-time loop through OPC UA on loopback, against the same run in simulation.

For every cell of controllers x twins x security (``--controllers pid adaptive --plants fast
calibrated --security both``) and ``--runs-per-cell`` seeds, it starts ``flexmpc serve-twin``
(real-time pace, pinned to CPU 1, the cell's twin and seed; Basic256Sha256 Sign&Encrypt with a
user login, or security None) and ``flexmpc run`` against it (CPU 0), both as the user would,
for ``--duration-s`` of wall clock on the constant 12 N reference, and keeps each run's JSON and
log in ``--out``.  Each run is repeated in simulation on the same twin, seed, reference and
duration (``flexmpc run --machine twin --simulated-time``, the same supervisor, engagement and
lift-off).  It prints, per run, the loop delay the run was designed for and the histogram of the
engaged periods' measured delays, the share at the design delay, the RMSE after engagement over
OPC UA and in simulation and their ratio, the exit status, the missed deadlines and the load
average; and a summary JSON (``--out``/summary.json).  The ``adaptive`` cells use models
identified here on each twin (``--samples``; ``--lags-fast``, ``--lags-calibrated``), or
``--model-fast`` / ``--model-calibrated``.

    python benchmarks/opcua_loop.py --out opcua_runs [--duration-s 15] [--runs-per-cell 5]
    python benchmarks/opcua_loop.py --out opcua_runs --controllers pid --plants fast \\
        --security insecure --runs-per-cell 2 --duration-s 5                     # a quick look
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
import time
from pathlib import Path

CLI = [sys.executable, "-m", "flexmpc.cli"]
PASSWORD = "loopback-benchmark"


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


def _pki(out: Path) -> tuple[list[str], list[str]]:
    pki = out / "pki"
    for name in ("server", "client"):
        if not (pki / f"{name}_cert.der").exists():
            subprocess.run(CLI + ["certs", "--out", str(pki), "--name", name], check=True,
                           capture_output=True)
    server = ["--cert", str(pki / "server_cert.der"), "--key", str(pki / "server_key.pem"),
              "--trust", str(pki / "client_cert.der"), "--user", "operator"]
    client = ["--cert", str(pki / "client_cert.der"), "--key", str(pki / "client_key.pem"),
              "--server-cert", str(pki / "server_cert.der"), "--user", "operator"]
    return server, client


def _model(out: Path, plant: str, lags: int, samples: int, given: Path | None) -> Path:
    if given is not None:
        return given
    path = out / f"model_{plant}.npz"
    if not path.exists():
        print(f"identifying on the {plant} twin ({samples} samples, lags {lags}) ...", flush=True)
        subprocess.run(CLI + ["identify", "--plant", plant, "--samples", str(samples), "--seed",
                              "0", "--lags", str(lags), "--out", str(path)],
                       check=True, capture_output=True, text=True)
    return path


def _one_run(args, out: Path, plant: str, controller: str, secure: bool, seed: int,
             model: Path | None, pki) -> dict:
    tag = f"{plant}_{controller}_{'secure' if secure else 'insecure'}_s{seed}"
    env = dict(os.environ, FLEXMPC_OPCUA_PASSWORD=PASSWORD)
    sec_server, sec_client = pki if secure else (["--insecure"], ["--insecure"])
    port = _free_port()
    server = subprocess.Popen(
        CLI + ["serve-twin", "--port", str(port), "--cpu", "1", "--plant", plant, "--seed",
               str(seed), "--extra-delay-periods", str(args.extra_delay_periods), *sec_server],
        env=env, text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    common = ["--controller", controller, "--reference", "constant", "--level-N", "12",
              "--duration-s", str(args.duration_s)]
    if model is not None:
        common += ["--model", str(model)]
    js, log = out / f"{tag}.json", out / f"{tag}.parquet"
    for p in (js, log):
        p.unlink(missing_ok=True)
    try:
        _wait_for(server, "serving the twin")
        load0 = os.getloadavg()
        run = subprocess.run(
            CLI + ["run", "--machine", f"opc.tcp://127.0.0.1:{port}", *sec_client, *common,
                   "--cpu", "0", "--json", str(js), "--log", str(log)],
            env=env, capture_output=True, text=True)
        load1 = os.getloadavg()
    finally:
        server.terminate()
        _, server_err = server.communicate(timeout=30)
    stalls = [line.strip() for line in server_err.splitlines() if "ms late" in line]
    if not js.exists():
        raise RuntimeError(f"flexmpc run failed ({run.returncode}): {run.stderr}")
    s = json.loads(js.read_text())
    sim_js = out / f"{tag}.sim.json"
    sim_js.unlink(missing_ok=True)
    subprocess.run(CLI + ["run", "--machine", "twin", "--plant", plant, "--seed", str(seed),
                          "--simulated-time", *common, "--json", str(sim_js)],
                   capture_output=True, text=True)
    sim = json.loads(sim_js.read_text())
    ld = s.get("loop_delay_periods", {})
    rm = [v for v in (s.get("rmse_engaged_N") or []) if v is not None]
    rs = [v for v in (sim.get("rmse_engaged_N") or []) if v is not None]
    opc, ref = (max(rm) if rm else None), (max(rs) if rs else None)
    return {
        "run": tag, "plant": plant, "controller": controller,
        "security": "Sign&Encrypt" if secure else "None", "seed": seed,
        "exit_status": run.returncode, "outcome": s.get("outcome"),
        "design_delay_periods": ld.get("design_periods"),
        "design_source": ld.get("design_source"),
        "engaged_delay_histogram": ld.get("engaged_histogram"),
        "engaged_share_at_design": ld.get("engaged_share_at_design"),
        "delay_histogram": ld.get("histogram"),
        "rmse_engaged_N": opc, "sim_rmse_engaged_N": ref,
        "ratio_to_sim": (opc / ref) if opc is not None and ref else None,
        "missed_deadline_share": s.get("missed_deadline_share"),
        "period_ms": s.get("period_ms"), "final_state": s.get("final_state"),
        "faults": s.get("fault_counts"),
        "server_stalls_over_30_ms": stalls,
        "load_average_before_after": [round(load0[0], 2), round(load1[0], 2)],
    }


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="directory for every run's files")
    ap.add_argument("--duration-s", type=float, default=15.0)
    ap.add_argument("--runs-per-cell", type=int, default=5)
    ap.add_argument("--controllers", nargs="+", default=["pid", "adaptive"])
    ap.add_argument("--plants", nargs="+", default=["fast", "calibrated"])
    ap.add_argument("--security", choices=("both", "secure", "insecure"), default="both")
    ap.add_argument("--extra-delay-periods", type=int, default=0,
                    help="serve-twin --extra-delay-periods (the what-if of a slower link)")
    ap.add_argument("--samples", type=int, default=20_000, help="identification samples")
    ap.add_argument("--lags-fast", type=int, default=2)
    ap.add_argument("--lags-calibrated", type=int, default=4)
    ap.add_argument("--model-fast", type=Path, default=None)
    ap.add_argument("--model-calibrated", type=Path, default=None)
    args = ap.parse_args()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    pki = _pki(out)
    secures = {"both": (True, False), "secure": (True,), "insecure": (False,)}[args.security]
    rows = []
    for plant in args.plants:
        model = None
        if "adaptive" in args.controllers:
            lags = args.lags_fast if plant == "fast" else args.lags_calibrated
            given = args.model_fast if plant == "fast" else args.model_calibrated
            model = _model(out, plant, lags, args.samples, given)
        for controller in args.controllers:
            for secure in secures:
                for seed in range(args.runs_per_cell):
                    row = _one_run(args, out, plant, controller, secure, seed,
                                   model if controller != "pid" else None, pki)
                    rows.append(row)
                    print(f"{row['run']:38s} d={row['design_delay_periods']} engaged "
                          f"{row['engaged_delay_histogram']} at design "
                          f"{_fmt(row['engaged_share_at_design'], '.4%')}  RMSE "
                          f"{_fmt(row['rmse_engaged_N'], '.4f')} N, sim "
                          f"{_fmt(row['sim_rmse_engaged_N'], '.4f')} N, x"
                          f"{_fmt(row['ratio_to_sim'], '.2f')}  exit {row['exit_status']}  "
                          f"missed {_fmt(row['missed_deadline_share'], '.3%')}  stalls "
                          f"{len(row['server_stalls_over_30_ms'])}  load "
                          f"{row['load_average_before_after']}", flush=True)
    doc = {
        "benchmark": "opcua_loop", "duration_s": args.duration_s,
        "extra_delay_periods": args.extra_delay_periods,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus": os.cpu_count(), "runs": rows,
    }
    (out / "summary.json").write_text(json.dumps(doc, indent=2))
    print(f"summary: {out / 'summary.json'}")


if __name__ == "__main__":
    main()
