"""Tracking figure like the paper's Figs. 9-11: each controller's forces against the reference,
and under them the tracking error.

The one figure of closed-loop runs: :func:`plot_tracking` draws a comparison (``flexmpc demo``,
``flexmpc compare``) and :meth:`flexmpc.sim.SimResult.plot` a single run, both through
:func:`draw_tracking`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flexmpc._paper import TABLE4_REFERENCES
from flexmpc.control.specs import row_colour
from flexmpc.report.figures import END_NAMES, draw_error_panel, new_figure, save_figure

__all__ = ["draw_tracking", "plot_tracking"]

_TITLE = "Reference tracking on the twin, adaptive vs standard NN-MPC (cf. Figs. 9-11)"


def draw_tracking(
    results: dict[str, dict[str, Any]],
    *,
    controllers: Sequence[str] = ("nnmpc", "adaptive"),
    references: Sequence[str] = TABLE4_REFERENCES,
    true_force_of: Sequence[str] = ("adaptive",),
    show_commands: bool = False,
    title: str = _TITLE,
):
    """The tracking figure as a matplotlib ``Figure`` (not saved, not closed).

    One block of rows per reference, one column per end: the reference and each controller's
    measured force (dashed, the true contact force of the controllers in ``true_force_of``);
    under it the tracking error, reference minus measured force, on its own axis sharing the
    time axis (:func:`~flexmpc.report.figures.draw_error_panel`); with ``show_commands``, the
    command voltages under that.

    Parameters
    ----------
    results : dict
        ``{controller: {reference: SimResult}}`` (as :class:`~flexmpc.sim.compare.Comparison`).
    controllers, references : sequence of str
        Those drawn (missing ones are skipped).
    true_force_of : sequence of str
        Controllers whose runs also show the true contact force (where known).
    show_commands : bool
        Add the command voltages under each reference's error panel.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    refs = [r for r in references if any(r in results.get(c, {}) for c in controllers)]
    heights = [2.4, 1.5] + ([1.5] if show_commands else [])
    per_ref = len(heights)
    nblocks = max(1, len(refs))
    fig, axes = new_figure(nblocks * per_ref, 2, width_in=12.5,
                           height_in=sum(heights) * nblocks + 0.6,
                           height_ratios=heights * nblocks, constrained=True)
    for i, ref in enumerate(refs):
        for k in range(2):
            ax = axes[per_ref * i, k]
            drawn_ref = False
            errors = []
            for name in controllers:
                res = results.get(name, {}).get(ref)
                if res is None:
                    continue
                if not drawn_ref:
                    ax.plot(res.time_s, res.reference_N[:, k], color="k", lw=1.2, label="reference")
                    drawn_ref = True
                # each controller in the colour it has in every figure (Figs. 9-11, Table IV)
                (line,) = ax.plot(res.time_s, res.y_N[:, k], color=row_colour(name),
                                  lw=0.7, label=name)
                color = line.get_color()  # the cycle's colour for a controller without a style
                errors.append((res.time_s, res.reference_N[:, k], res.y_N[:, k], color, name))
                if name in true_force_of and res.true_force_N is not None:
                    ax.plot(res.time_s, res.true_force_N[:, k], color=color, ls="--", lw=0.6,
                            alpha=0.6, label=f"{name}, true contact force")
                if show_commands:
                    cax = axes[per_ref * i + 2, k]
                    cax.step(res.time_s, res.u_V[:, k], where="post", color=color, lw=0.8,
                             label=name)
                    cax.set_ylabel("command (V)")
            draw_error_panel(axes[per_ref * i + 1, k], ax, errors)
            if show_commands:
                axes[per_ref * i + 2, k].sharex(ax)
                axes[per_ref * i + 1, k].tick_params(labelbottom=False)
            ax.set_title(f"{ref}: {END_NAMES[k]} flexure" if ref else f"{END_NAMES[k]} flexure")
            ax.set_ylabel("force (N)")
            if i == 0 and k == 1:
                # beside the plots, never over a curve
                ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for k in range(2):
        axes[-1, k].set_xlabel("time (s)")
    fig.suptitle(title)
    return fig


def plot_tracking(
    results: dict[str, dict[str, Any]],
    path: str | Path,
    *,
    controllers: Sequence[str] = ("nnmpc", "adaptive"),
    references: Sequence[str] = TABLE4_REFERENCES,
    **options: Any,
) -> Path:
    """:func:`draw_tracking` saved as a PNG at ``path`` (atomically); returns ``path``.

    Parameters
    ----------
    results : dict
        ``{controller: {reference: SimResult}}``.
    path : path of the PNG
    controllers, references : sequence of str
    **options
        ``true_force_of``, ``show_commands``, ``title`` of :func:`draw_tracking`.
    """
    fig = draw_tracking(results, controllers=controllers, references=references, **options)
    return save_figure(fig, path)
