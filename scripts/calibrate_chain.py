"""Calibration of the twin's signal chain against the paper's Table III (docs/twin.md).

For each candidate chain (I/O delay in periods, load-cell filter time constant, NARX lags): the
paper's pipeline on that twin -- identify it (pulse train, 50,000 samples, seed 0), then the
Table III step (12 -> 14 N, the simulation twin without disturbances) for lambda = 0.01, 0.1, 1
with the paper's solver (``adaptive-gd``, gradient descent, N = 100) and with the converged
Gauss-Newton solver (``adaptive``) -- and the open-loop 10-90 % rise time of the measured force.
Writes one JSON and, with --figure, the calibration figure.

    python scripts/calibrate_chain.py --out chain.json --figure docs/img/twin_calibration.png \
        --chains 0:0:2 1:0.02:2 1:0.02:4 1:0.04:4
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from flexmpc.experiments.common import SIMULATION_PLANT, closed_loop, mpc_settings
from flexmpc.ident import NarxConfig
from flexmpc.ident.identify import excitation_data, identify_on_data
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.sim.metrics import step_response

LAMBDAS = (0.01, 0.1, 1.0)
PAPER_RISE_MS = (40.0, 50.0, 65.0)
STEP_N = (12.0, 14.0)
HOLD_S = 2.0


def chain_params(delay: int, tau_s: float) -> PlantParams:
    return PlantParams(command_delay_periods=delay, loadcell_filter_time_constant_s=tau_s)


def open_loop_rise_ms(params: PlantParams) -> float:
    """10-90 % rise of the measured inner force for a 0.4 V step on both commands."""
    import dataclasses

    quiet = dataclasses.replace(params, disturbances=False, loadcell_resolution_N=0.0)
    twin = FlexurePrinterTwin(quiet)
    y0 = twin.reset(u0_V=(4.6, 1.0))
    y = np.vstack([np.tile(y0, (20, 1))] + [twin.step(np.array([5.0, 1.4])) for _ in range(100)])
    r = np.vstack([np.tile(y0, (20, 1)), np.tile(y[-1], (100, 1))])
    m = step_response(np.arange(120) * 0.01, y, r)
    return float(np.mean(m["rise_time_ms"]))


def run_chain(delay: int, tau_s: float, lags: int, samples: int) -> dict:
    params = chain_params(delay, tau_s)
    twin = FlexurePrinterTwin(params, seed=0)
    record = excitation_data(twin, n_samples=samples, seed=0)
    res = identify_on_data(record, config=NarxConfig(seed=0, n_y=lags, n_u=lags),
                           progress=False)
    model = res.model
    plant = {**params.to_dict(), **SIMULATION_PLANT}
    ref = {"kind": "step", "levels_N": list(STEP_N), "hold_s": HOLD_S}
    out: dict = {"command_delay_periods": delay, "loadcell_filter_time_constant_s": tau_s,
                 "lags": lags, "one_step_rmse_N": res.metrics["one_step_rmse_N"]["mean"],
                 "multi_step_rmse_N": res.metrics["multi_step_rmse_N"]["mean"],
                 "open_loop_rise_ms": open_loop_rise_ms(params), "rows": []}
    for lam in LAMBDAS:
        row: dict = {"lambda": lam}
        for name in ("adaptive-gd", "adaptive"):
            r = closed_loop(name, model, ref, seed=0, plant=plant,
                            settings=mpc_settings(lam=lam), trace_every_steps=1)
            if not r.get("finite", False):
                row[name] = {"diverged": r.get("diverged")}
                continue
            tr = r["trace"]
            rises = [v for v in r["rise_time_ms"] if v is not None]
            k0, k1 = int((HOLD_S - 0.1) / 0.01), int((HOLD_S + 0.4) / 0.01)
            row[name] = {"rise_time_ms": float(np.mean(rises)) if len(rises) == 2 else None,
                         "overshoot_pct": float(np.mean(r["overshoot_pct"])),
                         "true_overshoot_pct": float(np.mean(r["overshoot_true_force_pct"])),
                         "trace_t_s": tr["time_s"][k0:k1],
                         "trace_y_N": [v[0] for v in tr["y_N"][k0:k1]],
                         "trace_true_N": [v[0] for v in tr["true_force_N"][k0:k1]]}
        out["rows"].append(row)
        print(f"delay {delay} tau {tau_s:g} lags {lags} lambda {lam:g}: "
              + "  ".join(f"{n} rise {row[n].get('rise_time_ms')} ms os "
                          f"{row[n].get('overshoot_pct')} % true os "
                          f"{row[n].get('true_overshoot_pct')} %"
                          for n in ("adaptive-gd", "adaptive")), flush=True)
    return out


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    x = np.arange(len(LAMBDAS))
    width = 0.8 / (len(results) + 1)
    ax0.bar(x - 0.4 + width / 2, PAPER_RISE_MS, width, color="0.3", label="paper (Table III)")
    for i, res in enumerate(results):
        lab = (f"delay {res['command_delay_periods']}, filter "
               f"{1000 * res['loadcell_filter_time_constant_s']:g} ms, lags {res['lags']}")
        gd = [r["adaptive-gd"].get("rise_time_ms") or np.nan for r in res["rows"]]
        gn = [r["adaptive"].get("rise_time_ms") or np.nan for r in res["rows"]]
        xi = x - 0.4 + width * (i + 1.5)
        bars = ax0.bar(xi, gd, width, label=lab + " (GD)")
        ax0.plot(xi, gn, "k_", markersize=12, mew=2)
        _ = bars
    ax0.fill_between([-0.5, len(LAMBDAS) - 0.5], 0, 0, color="none")
    for j, p in enumerate(PAPER_RISE_MS):
        ax0.plot([j - 0.45, j + 0.45], [0.75 * p] * 2, ":", color="0.5")
        ax0.plot([j - 0.45, j + 0.45], [1.25 * p] * 2, ":", color="0.5")
    ax0.set_xticks(x, [f"λ = {v:g}" for v in LAMBDAS])
    ax0.set_ylabel("10-90 % rise time, ms")
    ax0.set_title("Table III: bars gradient descent (adaptive-gd),\n"
                  "black ticks Gauss-Newton (adaptive); dotted ±25 % of the paper")
    ax0.legend(fontsize=7, loc="upper left")
    best = results[-1]
    for name, style in (("adaptive-gd", "-"), ("adaptive", "--")):
        r = best["rows"][1][name]
        if "trace_t_s" in r:
            t = np.array(r["trace_t_s"]) - HOLD_S
            ax1.plot(1000 * t, r["trace_y_N"], style, label=f"{name}: measured (inner)")
            ax1.plot(1000 * t, r["trace_true_N"], style, alpha=0.5,
                     label=f"{name}: true contact force")
    ax1.axhline(STEP_N[1], color="0.6", lw=0.8)
    ax1.set_xlabel("time after the reference step, ms")
    ax1.set_ylabel("inner force, N")
    ax1.set_title(f"λ = 0.1 on the last chain ({best['command_delay_periods']} period, "
                  f"{1000 * best['loadcell_filter_time_constant_s']:g} ms, lags {best['lags']})")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--figure", type=Path)
    ap.add_argument("--samples", type=int, default=50_000)
    ap.add_argument("--chains", nargs="+", default=["0:0:2", "1:0.02:2"],
                    help="DELAY:FILTER_S:LAGS per candidate")
    args = ap.parse_args()
    results = []
    for spec in args.chains:
        d, tau, lags = spec.split(":")
        results.append(run_chain(int(d), float(tau), int(lags), args.samples))
        args.out.write_text(json.dumps(results, indent=1))
    if args.figure is not None:
        plot(results, args.figure)


if __name__ == "__main__":
    main()
