"""The working-space heat map: steady-state error and settled RMSE of each controller over set
points and machines, from :func:`flexmpc.experiments.working_space.assemble`'s JSON only."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flexmpc.report.figures import new_figure, save_figure

__all__ = ["plot_working_space", "plot_windup"]


def _grid(results: dict[str, Any], ctrl: str, key: str) -> tuple[np.ndarray, np.ndarray]:
    plants = list(results["plants"])
    n_sp = len(results["config"]["set_points_N"])
    g = np.full((len(plants), n_sp), np.nan)
    unreachable = np.zeros_like(g, dtype=bool)
    for i, name in enumerate(plants):
        for j, cell in enumerate(results["plants"][name]["cells"]):
            unreachable[i, j] = cell.get("reachable") is False
            c = cell.get(ctrl)
            if c is not None and c.get(key) is not None:
                g[i, j] = float(np.max(np.abs(c[key])))
    return g, unreachable


def plot_working_space(results: dict[str, Any], path: str | Path) -> Path:
    """Two rows (worse end's |steady-state error|, worse end's settled RMSE) by one column per
    controller; rows of each panel are the machines, columns the set points; unreachable cells
    (static sweep, actuator margin) are crossed out.  Log colour scale from 1 mN to 3 N."""
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    ctrls = results["config"]["controllers"]
    plants = list(results["plants"])
    labels = [f"{a:g}/{b:g}" for a, b in results["config"]["set_points_N"]]
    fig, axes = new_figure(2, len(ctrls), width_in=5.2 * len(ctrls), height_in=9.0)
    axes = np.atleast_2d(axes)
    norm = LogNorm(vmin=1e-3, vmax=3.0)
    cmap = plt.get_cmap("viridis").with_extremes(bad="#dddddd", over="#fde725", under="#440154")
    im = None
    for col, ctrl in enumerate(ctrls):
        for row, (key, what) in enumerate((("steady_state_error_N", "|steady-state error|"),
                                           ("rmse_N", "settled RMSE"))):
            ax = axes[row, col]
            ax.grid(False)
            g, unr = _grid(results, ctrl, key)
            im = ax.imshow(np.ma.masked_invalid(np.clip(g, 1e-3, None)), cmap=cmap, norm=norm,
                           aspect="auto")
            for i in range(g.shape[0]):
                for j in range(g.shape[1]):
                    if unr[i, j]:
                        ax.text(j, i, "x", ha="center", va="center", color="#d62728",
                                fontsize=9, fontweight="bold")
                    elif np.isfinite(g[i, j]) and g[i, j] >= 0.03:
                        ax.text(j, i, f"{g[i, j]:.2f}", ha="center", va="center", fontsize=5.5,
                                color="black" if g[i, j] > 0.3 else "white")
            ax.set_xticks(range(len(labels)), labels, rotation=70, fontsize=6.5)
            ax.set_yticks(range(len(plants)), plants if col == 0 else [""] * len(plants),
                          fontsize=7)
            ax.set_title(f"{ctrl}: {what}, worse end", fontsize=9.5)
            if row == 1:
                ax.set_xlabel("set point inner/outer, N")
            if col == len(ctrls) - 1:
                cb = fig.colorbar(im, ax=ax, fraction=0.05, pad=0.02)
                cb.set_label("N (log scale)")
    fig.text(0.5, 0.005, "numbers: cells at or above 0.03 N; x: unreachable (static sweep, "
             "10 % actuator margin); grey: not run", ha="center", fontsize=8)
    fig.suptitle("Working space: each cell the mean of its seeds", fontsize=11)
    return save_figure(fig, path)


def plot_windup(results: dict[str, Any], path: str | Path) -> Path | None:
    """The windup case per controller: the 100 ms moving mean of the measured force over the
    whole run, its deviation from 12 N after the return (with the 0.03 N band), and the
    commands."""
    wcfg = results["config"].get("windup", {"high_s": 20.0, "level_N": 12.0,
                                             "high_N": [40.0, 40.0]})
    high_s, level_N = float(wcfg["high_s"]), float(wcfg["level_N"])
    prof = results.get("profiles", {})
    runs = {k.split("/", 1)[1]: v for k, v in prof.items() if k.startswith("windup/")}
    if not runs:
        return None
    fig, axes = new_figure(3, 1, width_in=10.0, height_in=9.0)
    axes = axes[:, 0]
    for ctrl, v in runs.items():
        tr = v["trace"]
        t = np.asarray(tr["time_s"])
        mm = np.asarray(tr["moving_mean_N"], dtype=float)
        full = t >= 0.1  # the first 100 ms have no full window
        back = t >= high_s
        for end, ls in ((0, "-"), (1, "--")):
            name = ("inner", "outer")[end]
            line, = axes[0].plot(t[full], mm[full, end], lw=1.2, ls=ls, label=f"{ctrl} {name}")
            axes[1].plot(t[back] - high_s, mm[back, end] - level_N, lw=1.2, ls=ls,
                         color=line.get_color(),
                         label=f"{ctrl} {name} (from 1 s: {v['max_dev_after_1s_N']:.3f} N)"
                         if end == 0 else None)
            axes[2].plot(t, np.asarray(tr["u_V"])[:, end], lw=1.0, ls=ls, color=line.get_color(),
                         label=f"{ctrl} {name}")
    axes[0].axhline(level_N, color="k", lw=0.6)
    axes[0].set_ylabel("100 ms mean force, N")
    axes[0].set_title(f"Windup: {high_s:g} s at an unreachable {wcfg['high_N'][0]:g} N, then back to "
                      f"{level_N:g} N", fontsize=10)
    axes[0].legend(fontsize=7, ncol=3, loc="lower right")
    for y in (-0.03, 0.03):
        axes[1].axhline(y, color="#d62728", lw=0.8, ls=":")
    axes[1].axvline(1.0, color="k", lw=0.6, ls=":")
    axes[1].set_ylim(-0.3, 0.3)
    axes[1].set_xlabel("time after the return, s")
    axes[1].set_ylabel("100 ms mean - 12 N, N")
    axes[1].legend(fontsize=7, loc="upper right")
    axes[2].set_ylabel("command, V")
    axes[2].set_xlabel("time, s")
    axes[2].legend(fontsize=7, ncol=3, loc="center right")
    return save_figure(fig, path)
