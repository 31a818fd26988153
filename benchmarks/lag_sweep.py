"""The measurement behind ``identify``'s lag choice (docs/identification.md, "The lag order"):
prints JSON.

On a twin variant, one working-space pulse-train record (as ``flexmpc identify`` makes by
default), a NARX fit per lag order ``L = n_u = n_y`` (the default settings), and for each: its
test-split prediction RMSE (one-step and ``horizon_steps``-step) and the closed-loop RMSE of
``adaptive`` on the twin (the Table IV references, several twin seeds, settled 1 s as Table IV
is). Orders shorter than the loop delay are refused, as ``identify`` refuses them.

Usage::

    python benchmarks/lag_sweep.py --plant calibrated [--samples 50000] [--lags 1 2 3 4 5 6]
        [--seeds 10 11 12] [--save-models DIR] > sweep.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from flexmpc.control.registry import make_controller
from flexmpc.errors import InputError
from flexmpc.ident import NarxConfig, excitation_data, identify_on_data
from flexmpc.ident.region import DEFAULT_FORCE_RANGE_N, DEFAULT_MAX_SPLIT_N, find_command_region
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.params import plant_variant
from flexmpc.sim import make_reference, simulate_closed_loop
from flexmpc.sim.compare import DEFAULT_SETTLE_S
from flexmpc.sim.metrics import summary


def closed_loop_rmse_N(model, params, references, seeds) -> dict[str, list[float]]:
    """``adaptive``'s mean RMSE of the measured force per reference and twin seed, N."""
    out: dict[str, list[float]] = {}
    for ref in references:
        out[ref] = []
        for seed in seeds:
            twin = FlexurePrinterTwin(params, seed=seed)
            ctrl = make_controller("adaptive", model=model, input_limits_V=twin.input_limits_V,
                                   control_period_s=twin.control_period_s)
            run = simulate_closed_loop(twin, ctrl, make_reference(ref), seed=seed,
                                       settle_s=DEFAULT_SETTLE_S,
                                       history=max(4, model.max_lag + 1))
            out[ref].append(float(summary(run)["rmse_mean_N"]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plant", default="calibrated")
    ap.add_argument("--samples", type=int, default=50_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lags", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6])
    ap.add_argument("--seeds", type=int, nargs="+", default=[10, 11, 12])
    ap.add_argument("--references", nargs="+", default=["step", "ramp", "sine"])
    ap.add_argument("--save-models", type=Path, default=None)
    args = ap.parse_args()
    params = plant_variant(args.plant)
    twin = FlexurePrinterTwin(params, seed=args.seed)
    t0 = time.perf_counter()
    region = find_command_region(twin, DEFAULT_FORCE_RANGE_N, DEFAULT_MAX_SPLIT_N, seed=args.seed)
    data = excitation_data(twin, n_samples=args.samples, seed=args.seed, region=region)
    rows = []
    out = {"plant": args.plant, "samples": args.samples, "seed": args.seed,
           "twin_seeds": args.seeds, "collect_time_s": time.perf_counter() - t0, "rows": rows}
    for lag in args.lags:
        cfg = dataclasses.replace(NarxConfig(seed=args.seed), n_u=lag, n_y=lag)
        t1 = time.perf_counter()
        try:
            res = identify_on_data(data, config=cfg)
        except InputError as exc:
            rows.append({"lags": lag, "refused": str(exc)})
            continue
        fit_s = time.perf_counter() - t1
        if args.save_models is not None:
            args.save_models.mkdir(parents=True, exist_ok=True)
            res.model.save(args.save_models / f"{args.plant}_lags{lag}.npz")
        t2 = time.perf_counter()
        cl = closed_loop_rmse_N(res.model, params, args.references, args.seeds)
        rows.append({
            "lags": lag, "fit_time_s": fit_s, "closed_loop_time_s": time.perf_counter() - t2,
            "one_step_rmse_N": res.metrics["one_step_rmse_N"]["mean"],
            "multi_step_rmse_N": res.metrics["multi_step_rmse_N"]["mean"],
            "closed_loop_rmse_N": cl,
            "closed_loop_mean_N": {k: float(np.mean(v)) for k, v in cl.items()},
            "closed_loop_std_N": {k: float(np.std(v, ddof=1)) if len(v) > 1 else 0.0
                                  for k, v in cl.items()},
        })
        print(json.dumps(rows[-1]), flush=True, file=__import__("sys").stderr)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
