"""The calibration figure of docs/twin.md from the JSON of scripts/calibrate_chain.py and
scripts/table3_solver.py.

    python scripts/twin_calibration_figure.py --chains chain.json --solver t3_solver.json \
        --out docs/img/twin_calibration.png
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LAMBDAS = (0.01, 0.1, 1.0)
PAPER_RISE_MS = (40.0, 50.0, 65.0)
HOLD_S = 2.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--chains", type=Path, required=True)
    ap.add_argument("--solver", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    chains = json.loads(args.chains.read_text())
    solver = json.loads(args.solver.read_text())
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    ax0, ax1, ax2 = axes
    x = np.arange(len(LAMBDAS))
    width = 0.8 / (len(chains) + 1)
    ax0.bar(x - 0.4 + width / 2, PAPER_RISE_MS, width, color="0.3", label="paper (Table III)")
    for i, res in enumerate(chains):
        lab = (f"delay {res['command_delay_periods']}, filter "
               f"{1000 * res['loadcell_filter_time_constant_s']:g} ms, lags {res['lags']}")
        gd = [r["adaptive-gd"].get("rise_time_ms") or np.nan for r in res["rows"]]
        gn = [r["adaptive"].get("rise_time_ms") or np.nan for r in res["rows"]]
        xi = x - 0.4 + width * (i + 1.5)
        ax0.bar(xi, gd, width, label=lab)
        ax0.plot(xi, gn, "k_", markersize=11, mew=2)
    for j, p in enumerate(PAPER_RISE_MS):
        for f in (0.75, 1.25):
            ax0.plot([j - 0.45, j + 0.45], [f * p] * 2, ":", color="0.5")
    ax0.set_xticks(x, [f"λ = {v:g}" for v in LAMBDAS])
    ax0.set_ylabel("10-90 % rise time, ms")
    ax0.set_title("(a) plant chains: bars adaptive-gd (η = 0.9/L),\n"
                  "black ticks Gauss-Newton; dotted: paper ±25 %", fontsize=10)
    ax0.legend(fontsize=7, loc="upper left")

    for j, row in enumerate(solver["rows"]):
        gd_labels = [k for k in row if k.startswith("gradient")]
        divs = [float(re.search(r"/ ([0-9.]+)\)", k).group(1)) for k in gd_labels]
        rise = [row[k]["rise_time_ms"] for k in gd_labels]
        line, = ax1.plot(divs, rise, "o-", label=f"λ = {row['lambda']:g}, gradient descent")
        ax1.axhline(PAPER_RISE_MS[j], color=line.get_color(), ls=":", lw=1.2)
        ax1.plot([divs[0]], [row["Gauss-Newton"]["rise_time_ms"]], "k_", markersize=12, mew=2)
        for d, k in zip(divs, gd_labels, strict=True):
            ax1.annotate(f"{row[k]['overshoot_pct']:.1f} %", (d, row[k]["rise_time_ms"]),
                         textcoords="offset points", xytext=(4, -10), fontsize=6,
                         color=line.get_color())
    ax1.set_xscale("log")
    ax1.set_xlabel("fixed step η = (0.9 / L) / divisor, divisor (N = 100 iterations)")
    ax1.set_ylabel("10-90 % rise time, ms")
    ax1.set_title(f"(b) the solver on the {solver['plant']} twin: rise time and measured\n"
                  "overshoot vs the step size; dotted: paper; tick: Gauss-Newton", fontsize=10)
    ax1.legend(fontsize=7, loc="upper left")

    best = next((c for c in chains if c["command_delay_periods"] == 1
                 and c["lags"] == 4), chains[-1])
    r = best["rows"][1]["adaptive"]
    t = 1000 * (np.array(r["trace_t_s"]) - HOLD_S)
    keep = t <= 200
    ax2.plot(t[keep], np.array(r["trace_y_N"])[keep], "-", label="measured force (inner)")
    ax2.plot(t[keep], np.array(r["trace_true_N"])[keep], "--", label="true contact force (inner)")
    ax2.axhline(14.0, color="0.6", lw=0.8)
    ax2.set_xlabel("time after the reference step, ms")
    ax2.set_ylabel("force, N")
    ax2.set_title(f"(c) Gauss-Newton, λ = 0.1, delay {best['command_delay_periods']}, "
                  f"filter {1000 * best['loadcell_filter_time_constant_s']:g} ms:\n"
                  "the reading barely overshoots, the stamp is overdriven", fontsize=10)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)


if __name__ == "__main__":
    main()
