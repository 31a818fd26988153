"""Figures (matplotlib, Agg): each function takes results, never simulates, writes a PNG."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from flexmpc._io import atomic_path

__all__ = ["plot_pulse_train", "save_figure", "new_figure"]

END_NAMES = ("inner", "outer")
END_COLORS = ("#1f77b4", "#d62728")


def new_figure(nrows: int, ncols: int, *, width_in: float = 10.0, height_in: float = 6.0):
    """A figure on the Agg backend with a consistent style."""
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib

    matplotlib.use("Agg", force=False)
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, figsize=(width_in, height_in), squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    return fig, axes


def save_figure(fig, path: str | Path, dpi: int = 130) -> Path:
    """Save ``fig`` as PNG atomically and close it."""
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib.pyplot as plt

    path = Path(path)
    with warnings.catch_warnings():
        # matplotlib warns when placing a loc="best" legend takes longer than a second, which
        # depends on the machine's load, not on the figure
        warnings.filterwarnings("ignore", message='Creating legend with loc="best"')
        fig.tight_layout()
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return path


def plot_pulse_train(time_s: np.ndarray, u_V: np.ndarray, y_N: np.ndarray, path: str | Path) -> Path:
    """Inputs and load-cell responses of a pulse-train run, like the paper's Figs. 5-6.

    Parameters
    ----------
    time_s : ndarray, shape (n,)
    u_V : ndarray, shape (n, 2)
        Commands (inner, outer), V.
    y_N : ndarray, shape (n, 2)
        Measured forces, N.
    path : path of the PNG
    """
    fig, axes = new_figure(2, 2, width_in=12, height_in=6.5)
    for k in range(2):
        ax = axes[0, k]
        ax.step(time_s, u_V[:, k], where="post", color=END_COLORS[k], lw=1.0)
        ax.set_title(f"({'ab'[k]}) input to the {END_NAMES[k]} VCA")
        ax.set_ylabel("command (V)")
        ax = axes[1, k]
        ax.plot(time_s, y_N[:, k], color=END_COLORS[k], lw=0.8)
        ax.set_title(f"({'cd'[k]}) response of the {END_NAMES[k]} load cell")
        ax.set_ylabel("force (N)")
        ax.set_xlabel("time (s)")
    fig.suptitle("Pulse-train excitation of the twin (cf. paper Figs. 5-6)")
    return save_figure(fig, path)
