"""The figures show their point: an error panel under every tracking figure, Fig. 13's colours
fitted to its pressures, one y-scale for the bars compared in Table IV."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.control.protocol import ControllerInfo
from flexmpc.experiments.paper import paper_values
from flexmpc.report import plots
from flexmpc.report.figures import ERROR_LINEAR_N, ERROR_YLABEL, error_limits
from flexmpc.report.tracking import draw_tracking
from flexmpc.sim import SimResult
from tests.conftest import examples

#: Resolution of the twin's load cell, N: a step of it must show on the error axis.
QUANTUM_N = 0.03


def _close(fig) -> None:
    import matplotlib.pyplot as plt

    plt.close(fig)


def _step_reference(t: np.ndarray) -> np.ndarray:
    r = np.where(t < t[-1] / 2, 12.0, 14.0)
    return np.column_stack([r, r])


def _tracked(t: np.ndarray, r: np.ndarray, *, lag: int, offset_N: float, seed: int) -> np.ndarray:
    """A measured force: the reference ``lag`` samples late (a step's transient), an offset and
    the load cell's 0.03 N steps of noise."""
    rng = np.random.default_rng(seed)
    y = np.vstack([np.repeat(r[:1], lag, axis=0), r[:-lag]]) if lag else r.copy()
    y = y + offset_N + rng.normal(0.0, 0.02, r.shape)
    return np.round(y / QUANTUM_N) * QUANTUM_N


def _table4(t: np.ndarray, r: np.ndarray, *, lag: int) -> dict:
    traces, rmse = {}, {}
    for i, c in enumerate(("pid", "nnmpc", "adaptive")):
        y = _tracked(t, r, lag=lag, offset_N=0.02 * (1 - i), seed=i)
        traces[c] = {ref: {"time_s": t.tolist(), "y_N": y.tolist(), "reference_N": r.tolist()}
                     for ref in ("step", "ramp", "sine")}
        value = {"rmse_N": [0.05, 0.06], "rmse_mean_N": 0.05 + 0.02 * i}
        rmse[c] = {ref: value for ref in ("step", "ramp", "sine")}
    rmse["robust"] = {ref: {"rmse_N": [9.0, 9.0], "rmse_mean_N": 9.0}  # an outlier, clipped
                      for ref in ("step", "ramp", "sine")}
    return {"traces": traces, "rmse": rmse, "paper": paper_values()["table4"]}


def _sim_result(t: np.ndarray, r: np.ndarray, name: str, *, lag: int, seed: int) -> SimResult:
    y = _tracked(t, r, lag=lag, offset_N=0.01, seed=seed)
    info = tuple(ControllerInfo(solve_time_s=1e-5, cost=0.0, status="ok") for _ in t)
    return SimResult(time_s=t, y_N=y, u_V=np.full_like(y, 4.5), reference_N=r,
                     true_force_N=y + 0.01, info=info, controller_name=name)


def _error_axes(fig) -> list[tuple]:
    """Each force axis of ``fig`` with the error axis under it (the next axis of its column
    whose y-label names the error), checked for the label and the shared time axis."""
    force = [ax for ax in fig.axes if ax.get_ylabel() == "force (N)"]
    errors = [ax for ax in fig.axes if ax.get_ylabel() == ERROR_YLABEL]
    assert force and len(errors) == len(force), [ax.get_ylabel() for ax in fig.axes]
    pairs = []
    for f in force:
        below = [e for e in errors if e.get_subplotspec().colspan == f.get_subplotspec().colspan
                 and e.get_subplotspec().rowspan.start == f.get_subplotspec().rowspan.stop]
        assert len(below) == 1, "no error axis right under a force axis"
        e = below[0]
        assert f.get_shared_x_axes().joined(f, e), "the error axis does not share the time axis"
        pairs.append((f, e))
    return pairs


def _check_error_axis(err_ax, expected: list[np.ndarray]) -> None:
    """The error axis draws r − y of each curve, on symmetric limits covering every error,
    narrow enough for the load cell's 0.03 N steps to show."""
    lines = [ln.get_ydata() for ln in err_ax.get_lines()]
    for e in expected:
        assert any(np.array_equal(np.asarray(ln, dtype=float), e) for ln in lines)
    lo, hi = err_ax.get_ylim()
    assert lo == pytest.approx(-hi)
    peak = max(float(np.max(np.abs(e))) for e in expected)
    assert hi >= peak
    assert "error" in ERROR_YLABEL and "(N)" in ERROR_YLABEL
    if err_ax.get_yscale() == "linear":
        assert hi <= 2.5 * ERROR_LINEAR_N  # a 0.03 N step spans a sizeable share of the axis
    else:  # a transient: logarithmic beyond the linear band that shows the 0.03 N steps
        assert err_ax.get_yscale() == "symlog"
        assert err_ax.yaxis.get_transform().linthresh == ERROR_LINEAR_N
        assert QUANTUM_N < ERROR_LINEAR_N < peak


@pytest.mark.parametrize("lag", [0, 3])
@pytest.mark.parametrize("reference", ["step", "ramp", "sine"])
def test_figs_9_to_11_have_an_error_panel_under_each_end(reference, lag):
    t = np.arange(200) * 0.02
    r = _step_reference(t)
    table4 = _table4(t, r, lag=lag)
    fig = plots.draw_fig9_11(table4, reference, "Fig. 9")
    pairs = _error_axes(fig)
    assert len(pairs) == 2  # inner and outer end
    for k, (_force_ax, err_ax) in enumerate(pairs):
        expected = [np.asarray(tr[reference]["reference_N"])[:, k]
                    - np.asarray(tr[reference]["y_N"])[:, k] for tr in table4["traces"].values()]
        _check_error_axis(err_ax, expected)
        assert (err_ax.get_yscale() == "symlog") == (lag > 0)  # a 2 N transient needs the log part
    _close(fig)


@pytest.mark.parametrize("show_commands", [False, True])
def test_the_demo_and_compare_figure_has_an_error_panel_under_each_force_axis(show_commands):
    t = np.arange(300) * 0.01
    r = _step_reference(t)
    results = {name: {ref: _sim_result(t, r, name, lag=2 * i, seed=i)
                      for ref in ("step", "ramp", "sine")}
               for i, name in enumerate(("nnmpc", "adaptive"))}
    fig = draw_tracking(results, show_commands=show_commands)
    pairs = _error_axes(fig)
    assert len(pairs) == 6  # three references, two ends
    for f, e in pairs:
        k = 0 if "inner" in f.get_title() else 1
        ref = f.get_title().split(":")[0]
        _check_error_axis(e, [res[ref].reference_N[:, k] - res[ref].y_N[:, k]
                              for res in results.values()])
    if show_commands:
        commands = [ax for ax in fig.axes if ax.get_ylabel() == "command (V)"]
        assert len(commands) == 6
        for c in commands:
            assert any(c.get_shared_x_axes().joined(c, f) for f, _e in pairs)
    _close(fig)


def test_a_single_run_figure_has_its_error_panel():
    t = np.arange(250) * 0.02
    run = _sim_result(t, _step_reference(t), "pid", lag=1, seed=0)
    fig = run.plot()
    pairs = _error_axes(fig)
    assert len(pairs) == 2
    for k, (_f, e) in enumerate(pairs):
        _check_error_axis(e, [run.reference_N[:, k] - run.y_N[:, k]])
    _close(fig)


def test_error_limits_are_symmetric_cover_the_data_and_keep_the_quantum_visible():
    assert error_limits(0.0) == (ERROR_LINEAR_N, False)
    assert error_limits(QUANTUM_N) == (ERROR_LINEAR_N, False)
    lim, log = error_limits(0.15)
    assert not log and 0.15 <= lim <= 2.5 * ERROR_LINEAR_N
    lim, log = error_limits(2.0)  # a 2 N step's first sample
    assert log and lim >= 2.0
    assert error_limits(float("nan")) == (ERROR_LINEAR_N, False)


def _fig13(lo: float = 0.049, hi: float = 0.055) -> dict:
    rng = np.random.default_rng(0)
    strips = (np.arange(8) * 11.1 + 61.0).tolist()

    def section(a: float, b: float) -> dict:
        # a pressure rising across the width from a to b, a little noise along the print
        p = np.linspace(a, b, 8)[None, :] + rng.uniform(-2e-4, 2e-4, (40, 8))
        p = np.clip(p, lo, hi)
        pmap = {"time_s": (np.arange(40) * 0.1).tolist(), "pressure_MPa": p.tolist(),
                "strip_positions_mm": strips, "contact_width_mm": 88.9,
                "web_speed_mm_per_s": 1.0}
        return {"inner_mean_MPa": float(p[:, :4].mean()), "outer_mean_MPa": float(p[:, 4:].mean()),
                "abs_difference_MPa": float(abs(p[:, 4:].mean() - p[:, :4].mean())), "map": pmap}

    return {"film_range_MPa": [0.05, 0.2], "paper": paper_values()["fig13"],
            "maps": {"nnmpc": section(0.0515, 0.0525), "adaptive": section(0.052, 0.052)},
            "mismatch": {"maps": {"nnmpc": section(lo, hi), "adaptive": section(0.051, 0.0515)}}}


def _plotted_pressures(fig13: dict) -> np.ndarray:
    maps = [*fig13["maps"].values(), *fig13["mismatch"]["maps"].values()]
    return np.concatenate([np.ravel(m["map"]["pressure_MPa"]) for m in maps])


def test_fig13_colours_span_the_plotted_pressures_not_the_film_range():
    fig13 = _fig13()
    fig = plots.draw_fig13(fig13)
    data = _plotted_pressures(fig13)
    images = [im for ax in fig.axes for im in ax.get_images()]
    assert len(images) == 4
    tol = 1e-6
    for im in images:
        vmin, vmax = im.get_clim()
        assert data.min() - tol <= vmin < vmax <= data.max() + tol
        assert (vmin, vmax) != pytest.approx(plots.FILM_RANGE_MPA)
        assert vmax - vmin <= 1.01 * (data.max() - data.min())  # fitted, not padded
    assert len({im.get_clim() for im in images}) == 1  # one scale: the panels compare
    # the paper's scale is stated on the colour bar
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert any("0.05-0.2" in s and "paper" in s for s in labels), labels
    _close(fig)


def test_fig13_one_pressure_everywhere_still_gets_a_scale():
    fig13 = _fig13()
    for section in (fig13["maps"], fig13["mismatch"]["maps"]):
        for v in section.values():
            v["map"]["pressure_MPa"] = np.full((40, 8), 0.052).tolist()
    lo, hi = plots.pressure_limits(fig13)
    assert lo < 0.052 < hi and hi - lo < 2e-3
    fig = plots.draw_fig13(fig13)
    _close(fig)


def test_table4_bars_of_ours_and_the_papers_share_one_y_scale():
    t = np.arange(50) * 0.02
    table4 = _table4(t, _step_reference(t), lag=0)
    fig = plots.draw_table4_bars(table4)
    ours, paper = fig.axes[:2]
    assert "ours" in ours.get_title() and "paper" in paper.get_title()
    assert ours.get_ylim() == paper.get_ylim()
    assert ours.get_shared_y_axes().joined(ours, paper)
    top = ours.get_ylim()[1]
    paper_heights = [b.get_height() for b in paper.patches]
    assert paper_heights and max(paper_heights) <= top  # no paper bar is cut
    assert any("↑" in txt.get_text() for txt in ours.texts)  # the 9 N outlier is clipped, labelled
    assert paper.get_ylabel() == ours.get_ylabel() == "RMSE (N)"
    _close(fig)


def test_the_report_still_writes_every_figure_under_its_name(tmp_path):
    """The report HTML references the PNGs by name: the drawing functions keep them."""
    from flexmpc.report import writer

    t = np.arange(60) * 0.02
    table4 = _table4(t, _step_reference(t), lag=2)
    for name, reference, label in (("fig9_step.png", "step", "Fig. 9"),
                                   ("fig10_ramp.png", "ramp", "Fig. 10"),
                                   ("fig11_sine.png", "sine", "Fig. 11")):
        assert writer.FIGURES[name] == ("table4", plots.plot_tracking, (reference, label))
        assert plots.plot_tracking(table4, tmp_path / name, reference, label) == tmp_path / name
    assert writer.FIGURES["table4_bars.png"][1] is plots.plot_table4_bars
    assert writer.FIGURES["fig13_pressure_film.png"][1] is plots.plot_fig13
    assert plots.plot_table4_bars(table4, tmp_path / "table4_bars.png").is_file()
    assert plots.plot_fig13(_fig13(), tmp_path / "fig13_pressure_film.png").is_file()
    for png in tmp_path.iterdir():
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------- the rules, for every input
_peaks = st.floats(min_value=0.0, max_value=1e3, allow_nan=False)


@given(_peaks)
def test_any_error_axis_is_symmetric_covers_its_errors_and_shows_the_quantum(peak):
    lim, log = error_limits(peak)
    assert lim >= peak and lim >= ERROR_LINEAR_N
    assert log == (peak > 2 * ERROR_LINEAR_N)
    if not log:  # linear: a 0.03 N step spans at least an eighth of the half-range
        assert QUANTUM_N / lim >= QUANTUM_N / (2.3 * ERROR_LINEAR_N)


@settings(max_examples=examples(25), deadline=None)
@given(st.floats(min_value=0.001, max_value=0.3), st.floats(min_value=0.0, max_value=0.1))
def test_any_fig13_scale_lies_within_its_pressures(low, spread):
    fig13 = _fig13(lo=low, hi=low + spread)
    for maps in (fig13["maps"], fig13["mismatch"]["maps"]):
        for v in maps.values():
            p = np.asarray(v["map"]["pressure_MPa"])
            v["map"]["pressure_MPa"] = (low + spread * (p - p.min()) / max(np.ptp(p), 1e-12)
                                        ).tolist()
    data = _plotted_pressures(fig13)
    lo, hi = plots.pressure_limits(fig13)
    if data.max() - data.min() >= 1e-9:
        assert (lo, hi) == (pytest.approx(data.min()), pytest.approx(data.max()))
    else:  # one value: a hair around it
        assert lo < data.min() <= data.max() < hi and hi - lo <= 1e-3 + 1e-9


_rmse_rows = st.lists(st.floats(min_value=1e-3, max_value=50.0, allow_nan=False),
                      min_size=3, max_size=3)


@settings(max_examples=examples(20), deadline=None)
@given(st.lists(_rmse_rows, min_size=1, max_size=6))
def test_any_table4_bars_share_one_scale_that_holds_every_paper_bar(rows):
    table4 = {"rmse": {f"c{i}": {r: {"rmse_mean_N": v} for r, v in
                                 zip(("step", "ramp", "sine"), vals, strict=True)}
                       for i, vals in enumerate(rows)},
              "paper": paper_values()["table4"]}
    fig = plots.draw_table4_bars(table4)
    ours, paper = fig.axes[:2]
    assert ours.get_ylim() == paper.get_ylim() and ours.get_ylim()[0] == 0
    top = ours.get_ylim()[1]
    assert max(b.get_height() for b in paper.patches) <= top
    assert max(b.get_height() for b in ours.patches) <= top  # ours clipped to it, not cut
    clipped = [v for vals in rows for v in vals if v > top]
    assert len([t for t in ours.texts if "↑" in t.get_text()]) == len(clipped)
    _close(fig)
