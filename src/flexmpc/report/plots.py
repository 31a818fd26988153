"""Figures of the reproduction (matplotlib, Agg), each drawn from ``results.json`` sections only.

Every function takes one section of the results (as :func:`flexmpc.experiments.reproduce.
run_reproduction` writes it) and a PNG path, and returns the path, or ``None`` when the section
holds nothing to draw (a part that was unavailable or failed).
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from flexmpc._io import atomic_path
from flexmpc._paper import TABLE4_REFERENCES
from flexmpc.control.specs import row_colour, row_label
from flexmpc.report.figures import (
    END_COLORS,
    END_NAMES,
    draw_error_panel,
    new_figure,
    save_figure,
)
from flexmpc.report.figures_ident import plot_identification

__all__ = [
    "plot_fig7",
    "plot_table2_heatmap",
    "plot_table3_steps",
    "plot_fig8",
    "plot_tracking",
    "plot_table4_bars",
    "plot_fig12",
    "plot_fig13",
    "draw_fig9_11",
    "draw_table4_bars",
    "draw_fig13",
    "pressure_limits",
    "plot_table6",
    "plot_monte_carlo",
    "FILM_RANGE_MPA",
    "twin_name",
]

#: Film range of the paper's pressure-sensitive film (Fujifilm Prescale), MPa.
FILM_RANGE_MPA = (0.05, 0.2)

_label = row_label


def twin_name(section: Any, *, simulation: bool = False) -> str:
    """The twin a section ran on, in words: its ``twin`` field (set by the reproduction from
    its ``plant_variant``), or the default twin's words for results written before it."""
    words = section.get("twin") if isinstance(section, dict) else None
    if isinstance(words, str) and words:
        return words
    return "default simulation twin" if simulation else "default twin"


def _ok(section: Any) -> bool:
    return isinstance(section, dict) and section.get("status") not in ("unavailable", "error")


def plot_fig7(table1: dict[str, Any], path: str | Path) -> Path | None:
    """Fig. 7: actual and one-step predicted force on the test data, and the error, both ends."""
    f7 = table1.get("fig7") if _ok(table1) else None
    if not f7 or not f7.get("time_s"):
        return None
    return plot_identification(
        np.asarray(f7["time_s"]), np.asarray(f7["y_N"]), np.asarray(f7["prediction_N"]), path,
        lag=0, title=f"Fig. 7 on the {twin_name(table1)}: NARX network on the test data",
    )


def _grid(cells: list[dict[str, Any]], ms: list[int], ps: list[int], key: str) -> np.ndarray:
    g = np.full((len(ms), len(ps)), np.nan)
    for c in cells:
        if c["M"] in ms and c["P"] in ps and c.get(key) is not None:
            g[ms.index(c["M"]), ps.index(c["P"])] = c[key]
    return g


def _heat(ax: Any, grid: np.ndarray, ms: list[int], ps: list[int], title: str, *,
          unstable: np.ndarray | None = None, vmin: float | None = None,
          vmax: float | None = None, fmt: str = "{:.2f}", cmap: str = "viridis",
          cbar_label: str = "") -> None:
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib.pyplot as plt

    ax.grid(False)
    masked = np.ma.masked_invalid(grid)
    cm = plt.get_cmap(cmap).with_extremes(bad="#eeeeee")
    im = ax.imshow(masked, cmap=cm, vmin=vmin, vmax=vmax, aspect="auto", origin="upper")
    ax.set_xticks(range(len(ps)), [str(p) for p in ps], fontsize=7)
    ax.set_yticks(range(len(ms)), [str(m) for m in ms], fontsize=7)
    ax.set_xlabel("prediction horizon P")
    ax.set_ylabel("control horizon M")
    ax.set_title(title, fontsize=10)
    small = len(ps) <= 20 and len(ms) <= 10
    for i in range(len(ms)):
        for j in range(len(ps)):
            if unstable is not None and unstable[i, j]:
                ax.text(j, i, "–", ha="center", va="center", fontsize=9, color="#d62728",
                        fontweight="bold")
            elif np.isfinite(grid[i, j]) and small:
                v = grid[i, j]
                norm = (v - (vmin if vmin is not None else np.nanmin(grid))) / max(
                    1e-12, (vmax if vmax is not None else np.nanmax(grid))
                    - (vmin if vmin is not None else np.nanmin(grid)))
                ax.text(j, i, fmt.format(v), ha="center", va="center", fontsize=5.5,
                        color="white" if norm < 0.5 else "black")
    cb = ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
    cb.set_label(cbar_label)


def plot_table2_heatmap(table2: dict[str, Any], path: str | Path) -> Path | None:
    """Table II as heat maps: our mean RMSE over M x P (unstable cells '–') and the paper's."""
    if not _ok(table2) or not table2.get("cells"):
        return None
    cells = table2["cells"]
    ms, ps = list(range(1, 11)), list(range(1, 21))
    ours = _grid(cells, ms, ps, "mean_rmse_N")
    unstable = np.zeros_like(ours, dtype=bool)
    for c in cells:
        if not c["stable"] and c["M"] in ms and c["P"] in ps:
            unstable[ms.index(c["M"]), ps.index(c["P"])] = True
            ours[ms.index(c["M"]), ps.index(c["P"])] = np.nan
    paper = np.full((10, 20), np.nan)
    p_unst = np.zeros((10, 20), dtype=bool)
    for m_s, row in table2["paper"]["rows_from_P_equals_M_rmse_N"].items():
        m = int(m_s)
        for i, v in enumerate(row):
            if m + i <= 20:
                if v is None:
                    p_unst[m - 1, m - 1 + i] = True
                else:
                    paper[m - 1, m - 1 + i] = v
    fig, axes = new_figure(2, 1, width_in=11, height_in=8.5)
    finite = ours[np.isfinite(ours)]
    vmax = float(np.percentile(finite, 95)) if finite.size else None
    _heat(axes[0, 0], ours, ms, ps,
          f"ours: {table2['controller']} on the {twin_name(table2, simulation=True)} (grey: not run; red –: "
          f"unstable, {table2['n_unstable']} of {len(cells)} cells)",
          unstable=unstable, vmin=float(finite.min()) if finite.size else None, vmax=vmax,
          fmt="{:.3f}", cbar_label="mean RMSE (N)")
    _heat(axes[1, 0], paper, ms, ps, "paper Table II (red –: not stable)", unstable=p_unst,
          cbar_label="mean RMSE (N)")
    fig.suptitle("Table II: mean RMSE over step, ramp and sine references "
                 f"({twin_name(table2, simulation=True)})")
    return save_figure(fig, path)


def plot_table3_steps(table3: dict[str, Any], path: str | Path) -> Path | None:
    """The step responses behind Table III, one line per lambda, both ends."""
    if not _ok(table3):
        return None
    rows = [r for r in table3.get("rows", []) if r.get("trace")]
    if not rows:
        return None
    fig, axes = new_figure(1, 2, width_in=12, height_in=4.2)
    colors = ["#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b"]
    for k in range(2):
        ax = axes[0, k]
        ref = np.asarray(rows[0]["trace"]["reference_N"])
        t0 = np.asarray(rows[0]["trace"]["time_s"])
        ax.step(t0, ref[:, k], where="post", color="k", lw=1.0, ls=":", label="reference")
        for i, r in enumerate(rows):
            tr = r["trace"]
            ax.plot(tr["time_s"], np.asarray(tr["y_N"])[:, k], color=colors[i % 5], lw=1.1,
                    label=f"λ = {r['lambda']:g}")
        jumps = np.nonzero(np.diff(ref[:, k]))[0]
        if jumps.size:
            ts = t0[jumps[0] + 1]
            ax.set_xlim(ts - 0.12, ts + 0.2)
        ax.set_title(f"{END_NAMES[k]} end")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("force (N)")
        ax.legend(fontsize=8)
    fig.suptitle(f"Table III: step response of {table3['controller']} for each λ "
                 f"({twin_name(table3, simulation=True)})")
    return save_figure(fig, path)


def fig8_titles(fig8: dict[str, Any]) -> dict[str, str]:
    """Panel titles of Fig. 8 from the update each law's controller ran, as recorded in the
    results (``laws[law]["update"]["label"]``, ``["panel"]``)."""
    out = {}
    for law, v in fig8.get("laws", {}).items():
        v = v if isinstance(v, dict) else {}
        words = v.get("update", {}).get("label", law)
        out[law] = f"{v.get('panel', '')} {words} ({v.get('controller', '')})".strip()
    return out


def plot_fig8(fig8: dict[str, Any], path: str | Path) -> Path | None:
    """Fig. 8: force under each update law on the mismatched plant, both ends."""
    laws = {k: v for k, v in fig8.get("laws", {}).items() if isinstance(v, dict) and v.get("trace")}
    if not laws:
        return None
    titles = fig8_titles(fig8)
    fig, axes = new_figure(len(laws), 1, width_in=11, height_in=2.4 * len(laws) + 0.6)
    for i, (law, v) in enumerate(laws.items()):
        ax = axes[i, 0]
        tr = v["trace"]
        t = np.asarray(tr["time_s"])
        y = np.asarray(tr["y_N"])
        ax.plot(t, np.asarray(tr["reference_N"])[:, 0], color="k", ls=":", lw=1.0, label="reference")
        for k in range(2):
            ax.plot(t, y[:, k], color=END_COLORS[k], lw=1.0, label=f"{END_NAMES[k]}")
        sse = v.get("steady_state_error_N", [np.nan, np.nan])
        ax.set_title(f"{titles.get(law, law)} — steady-state error "
                     f"{sse[0]:+.3f} / {sse[1]:+.3f} N", fontsize=10)
        ax.set_ylabel("force (N)")
        lo, hi = np.nanpercentile(y, [1, 99]) if np.all(np.isfinite(y)) else (10, 14)
        ax.set_ylim(min(lo, 11.0) - 0.2, max(hi, 13.0) + 0.2)
        ax.legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"Fig. 8 on the {twin_name(fig8, simulation=True)}: update laws under a "
                 "model mismatch")
    return save_figure(fig, path)


def draw_fig9_11(table4: dict[str, Any], reference: str, fig_label: str = ""):
    """Figs. 9-11 as a matplotlib ``Figure`` (not saved), or ``None`` with no trace to draw.

    For each end the traced controllers' forces against the reference and, under them on an
    axis sharing the time axis, the tracking error (reference minus measured force,
    :func:`~flexmpc.report.figures.draw_error_panel`).
    """
    traces = {c: v[reference] for c, v in table4.get("traces", {}).items() if reference in v}
    if not traces:
        return None
    fig, axes = new_figure(4, 1, width_in=12, height_in=9.0, height_ratios=[2.2, 1.5] * 2,
                           constrained=True)
    for k in range(2):
        ax = axes[2 * k, 0]
        first = next(iter(traces.values()))
        ax.plot(first["time_s"], np.asarray(first["reference_N"])[:, k], color="k", lw=1.2,
                ls=":", label="reference")
        errors = []
        for c, tr in traces.items():
            rm = table4["rmse"].get(c, {}).get(reference, {}).get("rmse_N", [np.nan, np.nan])
            y = np.asarray(tr["y_N"])[:, k]
            ax.plot(tr["time_s"], y, lw=0.9, color=row_colour(c),
                    label=f"{_label(c)} (RMSE {rm[k]:.3f} N)")
            errors.append((tr["time_s"], np.asarray(tr["reference_N"])[:, k], y,
                           row_colour(c), _label(c)))
        draw_error_panel(axes[2 * k + 1, 0], ax, errors)
        ax.set_title(f"({'ab'[k]}) {END_NAMES[k]} flexure", fontsize=10)
        ax.set_ylabel("force (N)")
        # beside the plot, never over a curve
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"{fig_label} on the {twin_name(table4)}: {reference} reference")
    return fig


def plot_tracking(table4: dict[str, Any], path: str | Path, reference: str,
                  fig_label: str = "") -> Path | None:
    """Figs. 9-11: :func:`draw_fig9_11` saved as a PNG at ``path``."""
    fig = draw_fig9_11(table4, reference, fig_label)
    return None if fig is None else save_figure(fig, path)


def draw_table4_bars(table4: dict[str, Any]):
    """Table IV as grouped bars, ours (mean of the two ends) beside the paper's, on one y-scale
    (the two axes share it); a ``Figure`` (not saved), or ``None`` with nothing to draw."""
    rmse = {c: v for c, v in table4.get("rmse", {}).items()
            if isinstance(v, dict) and v.get("status") is None}
    if not rmse:
        return None
    refs = list(TABLE4_REFERENCES)
    ctrls = list(rmse)
    fig, axes = new_figure(1, 2, width_in=13, height_in=5.4)
    ours_ax, paper_ax = axes[0, 0], axes[0, 1]
    paper_ax.sharey(ours_ax)
    width = 0.8 / max(1, len(ctrls))
    table = {c: [rmse[c].get(r, {}).get("rmse_mean_N") or np.nan for r in refs] for c in ctrls}
    paper = table4["paper"]["rmse_N"]
    pc = list(paper)
    paper_v = np.array([paper[c][r] for c in pc for r in refs], dtype=float)
    paper_v = paper_v[np.isfinite(paper_v)]
    allv = np.array([v for vals in table.values() for v in vals], dtype=float)
    allv = allv[np.isfinite(allv)]
    # one scale for both: it holds every paper bar and ours but the far outliers (clipped and
    # labelled with their value)
    top = None
    if allv.size:
        med = float(np.median(allv))
        normal = allv[allv <= 5 * med]
        top = 1.35 * float(normal.max()) if normal.size else None
    if paper_v.size:
        top = max(top or 0.0, 1.1 * float(paper_v.max()))
    for i, c in enumerate(ctrls):
        vals = np.asarray(table[c], dtype=float)
        shown = np.minimum(vals, top) if top else vals
        x = np.arange(3) + i * width
        ours_ax.bar(x, shown, width, color=row_colour(c), label=_label(c))
        if top:
            for xi, v in zip(x, vals, strict=True):
                if np.isfinite(v) and v > top:
                    ours_ax.text(xi, top * 0.97, f"{v:.1f}↑", ha="center", va="top",
                                 fontsize=7, rotation=90, color="white")
    if top:
        ours_ax.set_ylim(0, top)
    ours_ax.set_xticks(np.arange(3) + 0.4 - width / 2, refs)
    ours_ax.set_ylabel("RMSE (N)")
    ours_ax.set_title(f"ours ({twin_name(table4)}; mean of the two ends' RMSEs; clipped bars "
                      "give their value)", fontsize=10)
    ours_ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    w2 = 0.8 / len(pc)
    for i, c in enumerate(pc):
        paper_ax.bar(np.arange(3) + i * w2, [paper[c][r] for r in refs], w2,
                     color=row_colour(c), label=_label(c))
    paper_ax.set_xticks(np.arange(3) + 0.4 - w2 / 2, refs)
    paper_ax.set_ylabel("RMSE (N)")
    paper_ax.tick_params(labelleft=True)
    paper_ax.set_title("paper Table IV (experiments); same y-scale as ours", fontsize=10)
    paper_ax.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    fig.suptitle(f"Table IV: tracking RMSE per controller and reference ({twin_name(table4)})")
    return fig


def plot_table4_bars(table4: dict[str, Any], path: str | Path) -> Path | None:
    """Table IV as grouped bars: :func:`draw_table4_bars` saved as a PNG at ``path``."""
    fig = draw_table4_bars(table4)
    return None if fig is None else save_figure(fig, path)


def plot_fig12(fig12: dict[str, Any], path: str | Path) -> Path | None:
    """Fig. 12: force at both ends over the run at 12 N, with the paper's 0.075 N band."""
    runs = {c: v for c, v in fig12.get("runs", {}).items() if isinstance(v, dict) and v.get("trace")}
    if not runs:
        return None
    fig, axes = new_figure(2, 1, width_in=12, height_in=6.5)
    bound = fig12.get("bound_N", 0.075)
    level = fig12.get("level_N", 12.0)
    for k in range(2):
        ax = axes[k, 0]
        for c, v in runs.items():
            tr = v["trace"]
            t = np.asarray(tr["time_s"])
            y = np.asarray(tr["y_N"])[:, k]
            ax.plot(t, y, lw=0.5, alpha=0.35, color=row_colour(c))
            win = max(1, int(round(1.0 / max(t[1] - t[0], 1e-9)))) if t.size > 1 else 1
            if y.size > win:
                mean = np.convolve(y, np.ones(win) / win, mode="valid")
                ax.plot(t[win - 1:], mean, lw=1.6, color=row_colour(c),
                        label=f"{_label(c)} (RMSE {v['rmse_N'][k]:.3f} N; thick: 1 s mean)")
        ax.axhline(level, color="k", lw=0.8, ls=":")
        ax.axhspan(level - bound, level + bound, color="#2ca02c", alpha=0.08,
                   label=f"±{bound} N (paper's RMSE bound)")
        # scale to the run after the start-up transient (left out of the RMSE too)
        late = [np.asarray(v["trace"]["y_N"])[np.asarray(v["trace"]["time_s"])
                                              >= fig12.get("skip_s", 0.0), k]
                for v in runs.values()]
        late = np.concatenate([x[np.isfinite(x)] for x in late])
        if late.size:
            span = max(float(np.max(np.abs(late - level))), 2 * bound) * 1.25
            ax.set_ylim(level - span, level + span)
        ax.set_ylabel("force (N)")
        ax.set_title(f"({'ab'[k]}) {END_NAMES[k]} flexure", fontsize=10)
        ax.legend(fontsize=8, loc="upper right")
    axes[1, 0].set_xlabel("time (s)")
    rev = fig12.get("one_revolution_s")
    frac = fig12["duration_s"] / rev if rev else None
    fig.suptitle(f"Fig. 12 on the {twin_name(fig12)}: 12 N at 1 mm/s, {fig12['duration_s']:.1f} s"
                 + (f" ({frac:.2f} revolution)" if frac else ""))
    return save_figure(fig, path)


def _half_means(m: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.asarray(m["pressure_MPa"])
    x = np.asarray(m["strip_positions_mm"])
    c = 0.5 * (x[0] + x[-1])
    length = np.asarray(m["time_s"]) * m["web_speed_mm_per_s"]
    return length, p[:, x < c].mean(axis=1), p[:, x > c].mean(axis=1)


def pressure_limits(fig13: dict[str, Any]) -> tuple[float, float] | None:
    """Colour limits of Fig. 13's maps, MPa: the smallest and largest pressure of every map
    drawn (one scale for all panels, so they compare), or ``None`` without a finite value.

    The twin's pressures fill a sliver of the paper's film range
    (:data:`FILM_RANGE_MPA`, 0.05-0.2 MPa), which would leave the maps one flat colour.
    """
    values = []
    for maps in (fig13.get("maps", {}), fig13.get("mismatch", {}).get("maps", {})):
        for c in ("nnmpc", "adaptive"):
            v = maps.get(c)
            if isinstance(v, dict) and v.get("map"):
                p = np.asarray(v["map"]["pressure_MPa"], dtype=float)
                values.append(p[np.isfinite(p)])
    allv = np.concatenate(values) if values else np.empty(0)
    if not allv.size:
        return None
    lo, hi = float(allv.min()), float(allv.max())
    if hi - lo < 1e-9:  # one value everywhere: a scale a hair around it
        lo, hi = lo - 5e-4, hi + 5e-4
    return lo, hi


def draw_fig13(fig13: dict[str, Any]):
    """Fig. 13 as a matplotlib ``Figure`` (not saved), or ``None`` with no map to draw: pressure
    across the width along the printed length for each controller on the nominal and the
    mismatched twin, on one colour scale fitted to the maps (:func:`pressure_limits`; the
    paper's film range is stated on the colour bar); below, the mean pressure of the inner and
    outer half along the length."""
    panels = []
    for cond, maps in ((f"nominal {twin_name(fig13)}", fig13.get("maps", {})),
                       (f"mismatched {twin_name(fig13)}",
                        fig13.get("mismatch", {}).get("maps", {}))):
        for c in ("nnmpc", "adaptive"):
            v = maps.get(c)
            if isinstance(v, dict) and v.get("map"):
                panels.append((cond, c, v))
    if not panels:
        return None
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib

    matplotlib.use("Agg", force=False)
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib.pyplot as plt

    film_lo, film_hi = fig13.get("film_range_MPa", FILM_RANGE_MPA)
    lo, hi = pressure_limits(fig13) or (film_lo, film_hi)
    n = len(panels)
    fig = plt.figure(figsize=(12, 1.9 * n + 3.0))
    gs = fig.add_gridspec(n + 1, 2, width_ratios=[40, 1], height_ratios=[1] * n + [1.5],
                          hspace=0.65, wspace=0.03)
    im = None
    for i, (cond, c, v) in enumerate(panels):
        m = v["map"]
        p = np.asarray(m["pressure_MPa"]).T  # strips x time
        length = np.asarray(m["time_s"]) * m["web_speed_mm_per_s"]
        width = m["contact_width_mm"]
        ax = fig.add_subplot(gs[i, 0])
        im = ax.imshow(p, aspect="auto", origin="lower", cmap=plt.get_cmap("viridis"), vmin=lo,
                       vmax=hi, extent=(length[0], length[-1], 0, width),
                       interpolation="nearest")
        ax.axhline(width / 2, color="w", lw=0.8, ls="--")
        ax.set_ylabel("width (mm)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(
            f"({'abcdefgh'[i]}) {_label(c)}, {cond}: inner {v['inner_mean_MPa']:.4f}, outer "
            f"{v['outer_mean_MPa']:.4f}, difference {v['abs_difference_MPa']:.4f} MPa",
            fontsize=9)
    cax = fig.add_subplot(gs[:n, 1])
    if im is not None:
        cb = fig.colorbar(im, cax=cax)
        cb.formatter.set_useOffset(False)
        cb.update_ticks()
        cb.set_label(f"pressure (MPa), scale fitted to the maps ({lo:.4f}-{hi:.4f}); the "
                     f"paper's film scale is {film_lo:g}-{film_hi:g} MPa", fontsize=8)
    ax = fig.add_subplot(gs[n, 0])
    styles = {f"nominal {twin_name(fig13)}": "-", f"mismatched {twin_name(fig13)}": "--"}
    for cond, c, v in panels:
        length, inner, outer = _half_means(v["map"])
        col = row_colour(c)
        ax.plot(length, inner, color=col, ls=styles[cond], lw=1.0,
                label=f"{_label(c)}, {cond}: inner")
        ax.plot(length, outer, color=col, ls=styles[cond], lw=2.2, alpha=0.5,
                label=f"{_label(c)}, {cond}: outer (thick)")
    ax.set_xlabel("printed length (mm)")
    ax.set_ylabel("half-width mean (MPa)", fontsize=8)
    ax.set_title("mean pressure of the inner (thin) and outer (thick) half along the print",
                 fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.32))
    pv = fig13["paper"]["inner_outer_difference_MPa"]
    fig.suptitle(f"Fig. 13 on the {twin_name(fig13)}: pressure film (paper: difference {pv['nnmpc']} MPa "
                 f"standard, {pv['adaptive']} MPa adaptive)")
    return fig


def plot_fig13(fig13: dict[str, Any], path: str | Path) -> Path | None:
    """Fig. 13: :func:`draw_fig13` saved as a PNG at ``path``."""
    fig = draw_fig13(fig13)
    if fig is None:
        return None
    # lazy: matplotlib is slow to import (and the backend is set first)
    import matplotlib.pyplot as plt

    # the grid is laid out by hand: save without tight_layout
    path = Path(path)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def plot_table6(table6: dict[str, Any], path: str | Path) -> Path | None:
    """Table VI: our median step time over M x P beside the paper's."""
    if not _ok(table6) or not table6.get("cells"):
        return None
    cells = [c for c in table6["cells"] if c.get("median_ms") is not None]
    if not cells:
        return None
    ms, ps = list(range(1, 11)), list(range(1, 21))
    ours = _grid(cells, ms, ps, "median_ms")
    paper = np.full((10, 20), np.nan)
    for m_s, row in table6["paper"]["rows_from_P_equals_M_ms"].items():
        m = int(m_s)
        for i, v in enumerate(row):
            paper[m - 1, m - 1 + i] = v
    fig, axes = new_figure(2, 1, width_in=11, height_in=8.5)
    _heat(axes[0, 0], ours, ms, ps, "ours: median step time on this machine (ms)", fmt="{:.2f}",
          cmap="magma", cbar_label="ms")
    _heat(axes[1, 0], paper, ms, ps, "paper Table VI: NI cRIO-9049, Intel Atom E3940 (ms)",
          fmt="{:.1f}", cmap="magma", cbar_label="ms")
    fig.suptitle(f"Table VI: computation time of {table6['controller']}, "
                 f"{table6['iterations']} iterations, in closed loop on the {twin_name(table6)}")
    return save_figure(fig, path)


def plot_monte_carlo(mc: dict[str, Any], path: str | Path) -> Path | None:
    """Monte Carlo: RMSE distribution per controller, and RMSE against web speed."""
    ctrls = {c: v for c, v in mc.get("controllers", {}).items() if v.get("worse_end_rmse_N")}
    if not ctrls:
        return None
    fig, axes = new_figure(1, 2, width_in=13, height_in=4.8)
    ax = axes[0, 0]
    data = [np.asarray(v["worse_end_rmse_N"]) for v in ctrls.values()]
    parts = ax.boxplot(data, showfliers=False)
    del parts
    rng = np.random.default_rng(0)
    for i, (c, d) in enumerate(zip(ctrls, data, strict=True)):
        ax.scatter(i + 1 + rng.uniform(-0.12, 0.12, d.size), d, s=12,
                   color=row_colour(c), alpha=0.7, zorder=3)
    ax.set_xticks(range(1, len(ctrls) + 1), [textwrap.fill(_label(c), 16) for c in ctrls],
                  fontsize=8)
    ax.axhline(mc.get("bound_N", 0.075), color="k", ls="--", lw=0.8, label="0.075 N")
    ax.set_yscale("log")
    # lazy: matplotlib is slow to import (and the backend is set first)
    from matplotlib.ticker import (
        FixedLocator,
        FormatStrFormatter,
        NullFormatter,
    )

    allv = np.concatenate(data)
    ticks = [t for t in (0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20)
             if allv.min() / 1.5 <= t <= allv.max() * 1.5]
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FormatStrFormatter("%.3g"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_ylabel("RMSE of the worse end (N)")
    ax.set_title(f"{len(mc.get('draws', []))} variants of the {twin_name(mc)}, its nominal "
                 "model", fontsize=10)
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    sweep = mc.get("speed_sweep", {})
    runs = [r for r in sweep.get("runs", []) if r.get("rmse_N")]
    if runs:
        v = [r["web_speed_mm_per_s"] for r in runs]
        for k in range(2):
            ax.plot(v, [r["rmse_N"][k] for r in runs], "o-", color=END_COLORS[k],
                    label=f"{END_NAMES[k]} end")
        ax.axhline(mc.get("bound_N", 0.075), color="k", ls="--", lw=0.8, label="0.075 N")
        lim = sweep.get("highest_speed_within_bound_mm_per_s")
        ax.set_xscale("log")
        ax.set_xlabel("web speed (mm/s)")
        ax.set_ylabel("RMSE (N)")
        ax.set_title(f"{_label(sweep.get('controller', 'adaptive'))} on the nominal "
                     f"{twin_name(mc)}: holds "
                     f"0.075 N up to {lim if lim is not None else '—'} mm/s", fontsize=10)
        ax.legend(fontsize=8)
    fig.suptitle("Beyond the paper: RMSE over plant variants and web speed (constant 12 N, "
                 f"{twin_name(mc)})")
    return save_figure(fig, path)
