"""Regenerate the figures and figures-of-merit of docs/twin.md.

    python scripts/twin_figures.py [--out docs/img]

Prints the measured numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from flexmpc.ident.excitation import PAPER_RANGES_V, pulse_train
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.report.figures import new_figure, plot_pulse_train, save_figure


def settle(p, u, n=150):
    twin = FlexurePrinterTwin(p)
    twin.reset(u0_V=u)
    for _ in range(n):
        twin.step(np.asarray(u, float))
    return twin.true_contact_force_N


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    out = ap.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    quiet = PlantParams(disturbances=False, loadcell_resolution_N=0.0)
    facts: dict = {}

    # static map over the identification box
    g1 = np.linspace(*PAPER_RANGES_V[0], 13)
    g2 = np.linspace(*PAPER_RANGES_V[1], 13)
    F = np.array([[settle(quiet, (a, b), n=5) for b in g2] for a in g1])
    fig, axes = new_figure(1, 2, width_in=11, height_in=4.5)
    for k, name in enumerate(("inner", "outer")):
        ax = axes[0, k]
        cs = ax.contourf(g2, g1, F[:, :, k], levels=16, cmap="viridis")
        ax.contour(g2, g1, F[:, :, k], levels=8, colors="w", linewidths=0.5)
        fig.colorbar(cs, ax=ax, label="force (N)")
        ax.set_xlabel("outer command u2 (V)")
        ax.set_ylabel("inner command u1 (V)")
        ax.set_title(f"static {name} load-cell force")
    save_figure(fig, out / "twin_static_map.png")
    U = np.array([(a, b) for a in g1 for b in g2])
    Fl = F.reshape(-1, 2)
    A = np.column_stack([U, np.ones(len(U))])
    coef, *_ = np.linalg.lstsq(A, Fl, rcond=None)
    res = Fl - A @ coef
    facts["static_force_range_N"] = [float(Fl.min()), float(Fl.max())]
    facts["affine_fit_max_dev_N"] = np.abs(res).max(axis=0).round(4).tolist()
    facts["affine_fit_rms_dev_N"] = np.sqrt((res**2).mean(axis=0)).round(4).tolist()
    f0 = settle(quiet, (4.75, 1.0))
    f1 = settle(quiet, (4.85, 1.0))
    f2 = settle(quiet, (4.75, 1.1))
    gain = np.column_stack([(f1 - f0) / 0.1, (f2 - f0) / 0.1])
    facts["static_gain_N_per_V"] = gain.round(3).tolist()
    facts["cross_coupling_ratio"] = [
        round(float(gain[1, 0] / gain[0, 0]), 3), round(float(gain[0, 1] / gain[1, 1]), 3)
    ]

    # step response
    twin = FlexurePrinterTwin(quiet)
    twin.reset(u0_V=(4.5, 1.0))
    before = twin.true_contact_force_N
    y = np.array([twin.step(np.array([5.0, 1.3])) for _ in range(60)])
    t = np.arange(1, 61) * 0.01
    settle_s = []
    for k in range(2):
        band = 0.02 * abs(y[-1, k] - before[k])
        outside = np.where(np.abs(y[:, k] - y[-1, k]) > band)[0]
        settle_s.append(float((outside[-1] + 1) * 0.01) if outside.size else 0.0)
    facts["step_2pct_settling_s"] = settle_s
    fig, axes = new_figure(1, 1, width_in=8, height_in=4)
    ax = axes[0, 0]
    ax.plot(np.r_[0, t], np.r_[before[0], y[:, 0]], "o-", ms=3, label="inner")
    ax.plot(np.r_[0, t], np.r_[before[1], y[:, 1]], "s-", ms=3, label="outer")
    ax.set_xlabel("time after the step (s)")
    ax.set_ylabel("load-cell force (N)")
    ax.set_title("step (4.5, 1.0) V -> (5.0, 1.3) V, disturbances off")
    ax.legend()
    save_figure(fig, out / "twin_step.png")

    # runout ripple over one print-roller revolution at 1 mm/s, constant command
    twin = FlexurePrinterTwin(PlantParams(), seed=0)
    twin.reset(seed=0)
    n = 17000
    yy = np.array([twin.step(np.array([4.75, 1.0])) for _ in range(n)])
    k1 = np.ones(100) / 100
    sm = np.array([np.convolve(yy[:, k], k1, mode="valid") for k in range(2)]).T
    facts["runout_ripple_p2p_1s_mean_N"] = np.ptp(sm, axis=0).round(3).tolist()
    facts["open_loop_std_N"] = yy.std(axis=0).round(4).tolist()
    fig, axes = new_figure(2, 1, width_in=10, height_in=5.5)
    tt = np.arange(n) * 0.01
    for k, name in enumerate(("inner", "outer")):
        ax = axes[k, 0]
        ax.plot(tt, yy[:, k], lw=0.4, alpha=0.6, label="load cell")
        ax.plot(tt[99:], sm[:, k], lw=1.5, label="1 s mean")
        ax.set_ylabel(f"{name} force (N)")
        ax.legend(loc="upper right")
    axes[1, 0].set_xlabel("time (s)")
    axes[0, 0].set_title("open loop at (4.75, 1.0) V over one print-roller revolution, 1 mm/s")
    save_figure(fig, out / "twin_runout.png")

    # pulse train (paper Figs. 5-6)
    twin = FlexurePrinterTwin(seed=0)
    u = pulse_train(3000, seed=0)
    y0 = twin.reset(seed=0, u0_V=u[0])
    ys = np.array([y0] + [twin.step(x) for x in u[:-1]])
    plot_pulse_train(np.arange(3000) * 0.01, u, ys, out / "twin_pulse_train.png")
    print(json.dumps(facts, indent=2))


if __name__ == "__main__":
    main()
