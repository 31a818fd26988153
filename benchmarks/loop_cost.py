"""Where a closed-loop period goes: the controller's step, the twin's step and the loop's own
Python, measured inside one ``simulate_closed_loop`` run, beside the kernel's median step and the
twin alone; with ``--against SRC`` the same for another source tree (``SRC`` a ``src``
directory, e.g. a worktree of an earlier commit), the two alternating ``--rounds`` times in
fresh processes, so that both see the same load.

    python benchmarks/loop_cost.py [--model m.npz] [--duration-s 5] [--rounds 3]
    python benchmarks/loop_cost.py --against ../before/src --rounds 5

Prints one line per run and the medians; per CPU second of the measuring thread, so another
process's load changes them less (it still shares the caches).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

_MEASURE = r"""
import json, sys, time
import numpy as np
from flexmpc import bench
from flexmpc.control.registry import make_controller
from flexmpc.ident import NarxNet
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import StepReference, simulate_closed_loop

model = NarxNet.load(sys.argv[1])
duration_s = float(sys.argv[2])
ref = StepReference(levels_N=(12.0, 14.0, 11.0, 13.0, 12.0), hold_s=2.0)
twin = FlexurePrinterTwin(seed=0)
ctrl = make_controller("adaptive", model=model, input_limits_V=twin.input_limits_V)
simulate_closed_loop(twin, ctrl, ref, 0.5, seed=0)  # compile and warm up
clock = time.thread_time_ns
step_c, step_p = ctrl.step, twin.step
ns_c, ns_p = [], []

def timed_ctrl(y, r):
    t = clock(); u = step_c(y, r); ns_c.append(clock() - t); return u

def timed_plant(u):
    t = clock(); y = step_p(u); ns_p.append(clock() - t); return y

ctrl.step, twin.step = timed_ctrl, timed_plant
t0 = clock()
res = simulate_closed_loop(twin, ctrl, ref, duration_s, seed=0)
loop_us = (clock() - t0) / res.time_s.size / 1e3
rec = bench.record_problems(make_controller("adaptive", model=model,
                                            input_limits_V=twin.input_limits_V), 500, seed=0)
late = getattr(ctrl.config, "late_weight", 0.0) > 0
kernel_us = float(np.median(bench.time_gauss_newton(rec.problems, late=late)[0])) / 1e3
twin_us = 1e6 / bench.twin_periods_per_s(2000)[1]
ctrl_us, plant_us = float(np.mean(ns_c)) / 1e3, float(np.mean(ns_p)) / 1e3
print(json.dumps({"loop_us": loop_us, "controller_us": ctrl_us, "twin_in_loop_us": plant_us,
                  "loop_python_us": loop_us - ctrl_us - plant_us, "kernel_us": kernel_us,
                  "twin_alone_us": twin_us, "in_loop_over_kernel": (loop_us - twin_us) / kernel_us}))
"""


def _measure(src: Path, model: Path, duration_s: float) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, "-c", _MEASURE, str(model), str(duration_s)],
                         env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--model", type=Path, help="model (.npz); default: one identified here")
    ap.add_argument("--duration-s", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--against", type=Path, help="another source tree to measure alternately")
    args = ap.parse_args(argv)
    here = Path(__file__).resolve().parents[1] / "src"
    model = args.model
    if model is None:
        model = Path("loop_cost_model.npz")
        if not model.exists():
            subprocess.run([sys.executable, "-m", "flexmpc", "identify", "--samples", "8000",
                            "--seed", "0", "--lags", "2", "--out", str(model)], check=True)
    trees = {"this tree": here} | ({} if args.against is None else {"against": args.against})
    runs: dict[str, list[dict]] = {k: [] for k in trees}
    for _ in range(args.rounds):
        for name, src in trees.items():
            r = _measure(src, model, args.duration_s)
            runs[name].append(r)
            print(f"{name:>9}: loop {r['loop_us']:6.1f} µs = controller {r['controller_us']:5.1f}"
                  f" + twin {r['twin_in_loop_us']:5.1f} (alone {r['twin_alone_us']:5.1f}) + "
                  f"loop {r['loop_python_us']:4.1f}; kernel {r['kernel_us']:5.1f} µs; "
                  f"in loop / kernel {r['in_loop_over_kernel']:.2f}x")
    med = {name: {k: statistics.median(r[k] for r in rs) for k in rs[0]}
           for name, rs in runs.items()}
    for name, m in med.items():
        print(f"median {name}: controller {m['controller_us']:.1f} µs "
              f"({m['controller_us'] / m['kernel_us']:.2f}x its kernel {m['kernel_us']:.1f} µs), "
              f"closed loop less twin alone {m['in_loop_over_kernel']:.2f}x the kernel")
    if "against" in med:
        print(f"this tree's closed-loop speed over the other's: "
              f"{med['against']['loop_us'] / med['this tree']['loop_us']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
