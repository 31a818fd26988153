"""Figures (matplotlib, Agg): each function takes results, never simulates, writes a PNG."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from flexmpc._io import atomic_path

__all__ = [
    "ERROR_YLABEL",
    "ERROR_LINEAR_N",
    "ERROR_MEAN_S",
    "draw_error_panel",
    "error_limits",
    "running_mean",
    "plot_pulse_train",
    "save_figure",
    "new_figure",
]

END_NAMES = ("inner", "outer")
END_COLORS = ("#1f77b4", "#d62728")

#: y-label of the tracking-error panel of every tracking figure.
ERROR_YLABEL = "error r − y (N)"
#: Half-width of the linear part of the error axis, N: errors within it (the load cell's
#: 0.03 N steps, the paper's 0.075 N bound) are drawn to a linear scale, larger ones (a step's
#: transient) to a logarithmic one, so that both show on one axis.
ERROR_LINEAR_N = 0.1
#: Window of the running mean drawn over each error, s.
ERROR_MEAN_S = 0.2


def new_figure(nrows: int, ncols: int, *, width_in: float = 10.0, height_in: float = 6.0,
               height_ratios: list[float] | None = None, constrained: bool = False):
    """A figure on the Agg backend with a consistent style.

    ``constrained``: laid out by matplotlib's constrained layout (each gap as wide as what lies
    in it: a force axis and its error panel close together) instead of ``tight_layout`` when
    saved.
    """
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib

    matplotlib.use("Agg", force=False)
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, figsize=(width_in, height_in), squeeze=False,
                             height_ratios=height_ratios,
                             layout="constrained" if constrained else None)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    return fig, axes


def error_limits(peak_N: float, linear_N: float = ERROR_LINEAR_N) -> tuple[float, bool]:
    """Half-range of an error axis whose largest error is ``peak_N``, and whether it needs the
    logarithmic part.

    Symmetric about zero and covering every error: linear up to ``2 * linear_N`` (at least
    ``±linear_N``, so the load cell's 0.03 N steps show), beyond that ``peak_N`` and a margin
    on a scale linear within ``±linear_N`` and logarithmic outside.
    """
    peak = float(peak_N) if np.isfinite(peak_N) else 0.0
    if peak <= 2.0 * linear_N:
        return max(linear_N, 1.15 * peak), False
    return 1.25 * peak, True


def running_mean(values: np.ndarray, n: int) -> np.ndarray:
    """Centred mean of ``n`` samples (fewer at the ends, NaNs left out), same shape."""
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    kernel = np.ones(max(1, int(n)))
    total = np.convolve(np.where(ok, v, 0.0), kernel, mode="same")
    count = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1.0), np.nan)


def draw_error_panel(ax, force_ax, curves, *, linear_N: float = ERROR_LINEAR_N,
                     mean_s: float = ERROR_MEAN_S) -> float:
    """The tracking-error panel of a force axis: reference minus measured force of each curve.

    The one place a tracking figure's error is drawn (Figs. 9-11 of the reproduction, the
    tracking figure of ``flexmpc demo``, ``compare --figure``, ``simulate --figure`` and
    :meth:`flexmpc.sim.SimResult.plot`).  ``ax`` shares the time axis of ``force_ax`` (whose time
    labels are then left to the panels under it).  Each curve's error is drawn per sample
    (thin) and as its running mean over ``mean_s`` (thick: an offset shows through the
    noise).  The y-axis is symmetric about zero and covers every error (:func:`error_limits`):
    linear, or, with errors beyond ``2 * linear_N`` (a step's transient), linear within
    ``±linear_N`` and logarithmic outside, so that a transient of a few newtons and the load
    cell's 0.03 N steps both show.

    Parameters
    ----------
    ax : matplotlib Axes
        The error panel, under ``force_ax``.
    force_ax : matplotlib Axes
        The force axis of the same end.
    curves : iterable of (time_s, reference_N, y_N, color, label)
        One per controller: times (n,), reference (n,) and measured force (n,) of one end, N.
    linear_N : float
        Half-width of the linear part of the axis, N.
    mean_s : float
        Window of the running mean, s.

    Returns
    -------
    float
        The half-range of the axis, N.
    """
    ax.sharex(force_ax)
    force_ax.tick_params(labelbottom=False)
    peak = 0.0
    means = []
    for t, r, y, color, label in curves:
        t = np.asarray(t, dtype=float)
        err = np.asarray(r, dtype=float) - np.asarray(y, dtype=float)
        (line,) = ax.plot(t, err, color=color, lw=0.6, alpha=0.55, label=label)
        finite = np.abs(err[np.isfinite(err)])
        if finite.size:
            peak = max(peak, float(finite.max()))
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        n = int(round(mean_s / dt)) if dt > 0 else 0
        if 1 < n < err.size:
            means.append((t, running_mean(err, n), line.get_color(), label))
    for t, mean, color, label in means:  # over every curve's samples
        ax.plot(t, mean, color=color, lw=1.8, label=f"{label}, {mean_s:g} s mean")
    ax.axhline(0.0, color="k", lw=0.8, zorder=1)
    lim, log = error_limits(peak, linear_N)
    note = f"thin: each sample; thick: {mean_s:g} s mean"
    if log:
        # lazy: matplotlib is slow to import (and the backend is set first)
        from matplotlib.ticker import FixedLocator, FormatStrFormatter, NullLocator

        ax.set_yscale("symlog", linthresh=linear_N, linscale=1.0)
        ticks = [0.05, 0.1] + [v for v in (1.0, 10.0, 100.0) if v <= lim]
        if len(ticks) == 2:  # no decade within the range: a tick in its logarithmic part
            ticks.append(max(v for v in (0.2, 0.3, 0.5) if v <= lim))
        ax.yaxis.set_major_locator(FixedLocator([-v for v in ticks[::-1]] + [0.0] + ticks))
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.yaxis.set_minor_locator(NullLocator())
        note += f"; log scale beyond ±{linear_N:g} N"
    ax.set_ylabel(ERROR_YLABEL, fontsize=9)
    ax.set_title(note, fontsize=8, loc="left")
    ax.tick_params(axis="y", labelsize=8)
    ax.set_ylim(-lim, lim)
    return lim


def save_figure(fig, path: str | Path, dpi: int = 130, *, exclusive: bool = False) -> Path:
    """Save ``fig`` as PNG atomically and close it (``exclusive``: never replace an existing
    file at ``path``; :class:`flexmpc._io.AtomicFile`)."""
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib.pyplot as plt

    path = Path(path)
    with warnings.catch_warnings():
        # matplotlib warns when placing a loc="best" legend takes longer than a second, which
        # depends on the machine's load, not on the figure
        warnings.filterwarnings("ignore", message='Creating legend with loc="best"')
        if fig.get_layout_engine() is None:
            fig.tight_layout()
        try:
            with atomic_path(path, suffix=".png", exclusive=exclusive) as tmp:
                fig.savefig(tmp, dpi=dpi, format="png")
        finally:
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
