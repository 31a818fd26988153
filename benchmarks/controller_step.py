"""Controller-step speed against peers in one run (the library behind ``flexmpc bench``).

Times, on the same problems recorded from a closed loop of the default adaptive NN-MPC on the
twin: the numba step (default solver and settings: Gauss-Newton), its numpy reference, the
Gauss-Newton kernel, the paper's gradient descent (N = 100), CasADi + IPOPT warm-started on the
identical cost, and the exported C step of the default; the cost each
reaches against a converged optimum; the twin's and the closed loop's periods per second; the
Table VI grid.  Prints JSON (see ``docs/performance.md`` for the keys).

Usage::

    python benchmarks/controller_step.py [--model m.npz] [--quick] > bench.json
"""

from __future__ import annotations

import argparse
import json
import sys

from flexmpc.bench import BenchConfig, run_bench


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="identified model, .npz (default: fit one on the twin)")
    ap.add_argument("--quick", action="store_true", help="fewer problems, coarse Table VI grid")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    model = None
    if args.model:
        from flexmpc.ident import NarxNet

        model = NarxNet.load(args.model)
    cfg = BenchConfig.quick() if args.quick else BenchConfig()
    cfg = BenchConfig(**{**cfg.__dict__, "seed": args.seed})
    result = run_bench(model, cfg, progress=lambda msg: print(f"... {msg}", file=sys.stderr))
    result["command"] = "python benchmarks/controller_step.py" + " ".join(
        [""] + (argv if argv is not None else sys.argv[1:]))
    print(json.dumps(result, indent=1, allow_nan=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
