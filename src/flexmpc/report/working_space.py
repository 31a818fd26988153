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
    """The windup case per controller: measured force and its 100 ms moving mean, with the
    return to 12 N."""
    prof = results.get("profiles", {})
    runs = {k.split("/", 1)[1]: v for k, v in prof.items() if k.startswith("windup/")}
    if not runs:
        return None
    fig, axes = new_figure(2, 1, width_in=10.0, height_in=6.5)
    axes = axes[:, 0]
    for ctrl, v in runs.items():
        tr = v["trace"]
        t = np.asarray(tr["time_s"])
        mm = np.asarray(tr["moving_mean_N"])
        axes[0].plot(t, mm[:, 0], lw=1.2, label=f"{ctrl} inner")
        axes[0].plot(t, mm[:, 1], lw=1.2, ls="--", label=f"{ctrl} outer")
        axes[1].plot(t, np.asarray(tr["u_V"])[:, 0], lw=1.0, label=f"{ctrl} inner")
        axes[1].plot(t, np.asarray(tr["u_V"])[:, 1], lw=1.0, ls="--", label=f"{ctrl} outer")
    axes[0].axhline(12.0, color="k", lw=0.6)
    axes[0].set_ylabel("100 ms mean force, N")
    axes[0].set_title("Windup: 20 s at an unreachable 40 N, then back to 12 N", fontsize=10)
    axes[0].legend(fontsize=7, ncol=3)
    axes[1].set_ylabel("command, V")
    axes[1].set_xlabel("time, s")
    axes[1].legend(fontsize=7, ncol=3)
    return save_figure(fig, path)
