"""Tracking figure like the paper's Figs. 9-11: adaptive vs standard NN-MPC per reference."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flexmpc.report.figures import END_NAMES, new_figure, save_figure

__all__ = ["plot_tracking"]

_STYLE = {"adaptive": ("#d62728", "-"), "nnmpc": ("#1f77b4", "-"), "pid": ("#2ca02c", "-"),
          "robust": ("#9467bd", "-")}


def plot_tracking(
    results: dict[str, dict[str, Any]],
    path: str | Path,
    *,
    controllers: Sequence[str] = ("nnmpc", "adaptive"),
    references: Sequence[str] = ("step", "ramp", "sine"),
) -> Path:
    """One row per reference, one column per end: the reference and each controller's measured
    force (and, dashed, the adaptive run's true contact force).

    Parameters
    ----------
    results : dict
        ``{controller: {reference: SimResult}}`` (as :class:`~flexmpc.sim.compare.Comparison`).
    path : path of the PNG
    controllers, references : sequence of str
        Those drawn (missing ones are skipped).
    """
    refs = [r for r in references if any(r in results.get(c, {}) for c in controllers)]
    fig, axes = new_figure(max(1, len(refs)), 2, width_in=12, height_in=3.2 * max(1, len(refs)))
    for i, ref in enumerate(refs):
        for k in range(2):
            ax = axes[i, k]
            drawn_ref = False
            for name in controllers:
                res = results.get(name, {}).get(ref)
                if res is None:
                    continue
                if not drawn_ref:
                    ax.plot(res.time_s, res.reference_N[:, k], color="k", lw=1.2, label="reference")
                    drawn_ref = True
                color, ls = _STYLE.get(name, (None, "-"))
                ax.plot(res.time_s, res.y_N[:, k], color=color, ls=ls, lw=0.7, label=name)
                if name == "adaptive" and res.true_force_N is not None:
                    ax.plot(res.time_s, res.true_force_N[:, k], color=color, ls="--", lw=0.6,
                            alpha=0.6, label="adaptive, true contact force")
            ax.set_title(f"{ref}: {END_NAMES[k]} flexure")
            ax.set_ylabel("force (N)")
            if i == len(refs) - 1:
                ax.set_xlabel("time (s)")
            if i == 0 and k == 0:
                ax.legend(fontsize=7, loc="best")
    fig.suptitle("Reference tracking on the twin, adaptive vs standard NN-MPC (cf. Figs. 9-11)")
    return save_figure(fig, path)
