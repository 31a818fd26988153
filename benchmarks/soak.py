"""Soak: one simulated hour (360,000 periods) of closed loop on the twin with random faults.

Every kind of fault of :mod:`flexmpc.runtime.faults` (NaN/inf on one or both cells, frozen and
stale sensors, out-of-range values, spikes, solver NaN, exceptions, overruns) at random times; an
operator model re-arms one second after each safe stop.  Prints JSON: non-finite commands, limit
and rate violations (all must be 0), the largest output bias, the state shares, the force RMSE
while RUNNING and the growth of resident memory (must stay under 20 MB).

    python benchmarks/soak.py [--duration-s 3600] [--model M.npz] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import logging
import platform

from flexmpc.runtime.soak import run_soak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--duration-s", type=float, default=3600.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fault-rate-per-s", type=float, default=0.02)
    ap.add_argument("--model", default=None, help="model for the adaptive controller (else PI)")
    args = ap.parse_args()
    logging.getLogger("flexmpc.runtime").setLevel(logging.ERROR)
    r = run_soak(args.duration_s, seed=args.seed, fault_rate_per_s=args.fault_rate_per_s,
                 model_path=args.model)
    r["passed"] = bool(
        r["nonfinite_commands"] == 0 and r["limit_violations"] == 0 and r["rate_violations"] == 0
        and r["rss_growth_MB"] < 20.0
    )
    print(json.dumps({"benchmark": "soak", "machine": platform.machine(), **r}, indent=2))


if __name__ == "__main__":
    main()
