"""The reproduction report: ``report.md`` and a self-contained ``report.html`` (figures embedded
as base64 PNG), each table beside the paper's values.  Reads results only; never simulates.

The report is built once as a list of blocks (headings, paragraphs, tables, figures) and rendered
to both formats, so the two always say the same.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flexmpc import _io
from flexmpc._io import atomic_open
from flexmpc._paper import TABLE4_REFERENCES
from flexmpc.control.specs import row_label
from flexmpc.errors import InputError
from flexmpc.report import plots, story

__all__ = ["write_report", "load_results", "build_blocks", "REQUIRED_KEYS", "FIGURES"]

#: Sections the report expects (those of ``results.json``).
REQUIRED_KEYS = ("table1", "table2", "table3", "fig8", "table4", "fig12", "fig13", "table5",
                 "table6", "table7", "monte_carlo")

#: PNG name -> (results key, plotting function, extra arguments).
FIGURES: dict[str, tuple[str, Callable[..., Any], tuple]] = {
    "fig7_identification.png": ("table1", plots.plot_fig7, ()),
    "table2_heatmap.png": ("table2", plots.plot_table2_heatmap, ()),
    "table3_steps.png": ("table3", plots.plot_table3_steps, ()),
    "fig8_update_laws.png": ("fig8", plots.plot_fig8, ()),
    "table4_bars.png": ("table4", plots.plot_table4_bars, ()),
    "fig9_step.png": ("table4", plots.plot_tracking, ("step", "Fig. 9")),
    "fig10_ramp.png": ("table4", plots.plot_tracking, ("ramp", "Fig. 10")),
    "fig11_sine.png": ("table4", plots.plot_tracking, ("sine", "Fig. 11")),
    "fig12_one_revolution.png": ("fig12", plots.plot_fig12, ()),
    "fig13_pressure_film.png": ("fig13", plots.plot_fig13, ()),
    "table6_timing.png": ("table6", plots.plot_table6, ()),
    "monte_carlo.png": ("monte_carlo", plots.plot_monte_carlo, ()),
}

Block = tuple


def load_results(path: str | Path) -> dict[str, Any]:
    """Read ``results.json``, refusing a file that is missing, unreadable or lacks a section.

    Raises
    ------
    InputError
        Naming the file and what is wrong with it.
    """
    path = Path(path)
    text = _io.read_text_bounded(path, max_bytes=_io.MAX_RESULTS_BYTES, what="results file",
                                kind="JSON")
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise InputError(f"results file {str(path)!r} is not readable JSON: {exc}") from None
    _check_results(data, f"results file {str(path)!r}")
    return data


def _check_results(results: Any, what: str) -> None:
    if not isinstance(results, dict):
        raise InputError(f"{what} must be a JSON object with the keys {', '.join(REQUIRED_KEYS)}")
    missing = [k for k in REQUIRED_KEYS if k not in results]
    if missing:
        raise InputError(f"{what} lacks the section(s) {', '.join(missing)}")


# ---------------------------------------------------------------------------------- helpers
def _f(x: Any, digits: int = 3, unit: str = "") -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        s = f"{x:.{digits}f}"
        return f"{s} {unit}".strip()
    return str(x)


def _pair(x: Any, digits: int = 3) -> str:
    if not isinstance(x, (list, tuple)) or len(x) != 2:
        return "—"
    return f"{_f(x[0], digits)} / {_f(x[1], digits)}"


def _status(section: Any) -> str | None:
    if isinstance(section, dict) and section.get("status") in ("unavailable", "error"):
        return f"{section['status']}: {section.get('reason', '')}"
    return None


_label = row_label


# --------------------------------------------------------------------------------- sections
def _meta_blocks(results: dict[str, Any]) -> list[Block]:
    meta = results.get("meta", {})
    cit = meta.get("citation") or results.get("table1", {}).get("paper", {})
    cfg = meta.get("config", {})
    times = meta.get("times_s", {})
    runner = meta.get("runner", {})
    out: list[Block] = [("h1", "Reproduction of Yan & Du (2022) on the digital twin")]
    if isinstance(cit, dict) and cit.get("text"):
        out.append(("p", f"Paper: {cit['text']}"))
    out += _verdict_blocks(results)
    out.append(("h2", "The run"))
    out.append(("p", (
        "Every number below was measured on flexmpc's digital twin of the printing module, not "
        "on the paper's machine; the paper's values stand beside ours for comparison. Tables II "
        "and III and Fig. 8 were simulations in the paper and run here on the twin without "
        "disturbances; the rest ran on the twin with runout, web-tension ripple, drift, "
        f"load-cell noise and 0.03 N quantisation. Twin: {_variant_words(cfg)}.")))
    rows = [
        ["configuration", str(cfg.get("name", "—"))],
        ["runner", f"{runner.get('mode', '—')}, {runner.get('workers', '—')} worker(s)"],
        ["identification", _f(times.get("identification_s"), 1, "s")],
        ["simulations", _f(times.get("simulations_s"), 1, "s")],
        ["timing (Tables VI-VII)", _f(times.get("timing_s"), 1, "s")],
        ["total", _f(times.get("total_s"), 1, "s")],
        ["tasks", f"{meta.get('n_tasks', '—')} ({_f(meta.get('task_time_s'), 0, 's')} of task time)"],
        ["identification samples", str(cfg.get("ident_samples", "—"))],
        ["NARX lags of the controllers' model", _lags_words(meta)],
        ["seed", str(cfg.get("seed", "—"))],
    ]
    out.append(("table", ["run", ""], rows))
    failed = meta.get("failed_tasks") or {}
    if failed:
        out.append(("p", f"**{len(failed)} task(s) failed**; their cells show '—':"))
        out.append(("table", ["task", "error"],
                    [[k, v.splitlines()[0] if v else ""] for k, v in list(failed.items())[:30]]))
    return out


#: Section titles of the verdicts (``phenomenon``) the opening summarises, in report order.
VERDICT_TITLES = {"table1": "Table I", "table2": "Table II", "table3": "Table III",
                  "fig8": "Fig. 8", "table4": "Table IV", "fig12": "Fig. 12", "fig13": "Fig. 13",
                  "table5": "Table V", "table6": "Table VI", "table7": "Table VII",
                  "monte_carlo": "Monte Carlo"}


def _verdict_blocks(results: dict[str, Any]) -> list[Block]:
    """The opening: the paper's phenomena that appear here, who wins Table IV on which metric
    beside the paper's values, and why the controllers that differ do
    (:mod:`flexmpc.report.story`)."""
    out: list[Block] = [("h2", "Verdict")]
    verdicts = {title: results[key]["phenomenon"] for key, title in VERDICT_TITLES.items()
                if isinstance(results.get(key), dict)
                and isinstance(results[key].get("phenomenon"), dict)}
    if verdicts:
        out.append(("p", story.phenomena_story(verdicts)))
    t4 = results.get("table4")
    if not isinstance(t4, dict) or _status(t4) or not isinstance(t4.get("rmse"), dict):
        return out + [("p", "Table IV has no results to compare the controllers by.")]
    paper = (t4.get("paper") or {}).get("rmse_N") or {}
    out += [("p", text) for text in story.table4_story(t4["rmse"], paper,
                                                        mismatch_N=_mismatch_offsets(results))]
    return out


def _mismatch_offsets(results: dict[str, Any]) -> dict[str, float] | None:
    """Worst steady-state error per controller under the model mismatch of Fig. 8, N."""
    laws = (results.get("fig8") or {}).get("laws")
    if not isinstance(laws, dict):
        return None
    out = {}
    for law in laws.values():
        if isinstance(law, dict) and law.get("controller") and not law.get("status"):
            err = [abs(float(v)) for v in law.get("steady_state_error_N") or []
                   if isinstance(v, (int, float))]
            if err:
                out[law["controller"]] = max(err)
    return out or None


def _variant_words(cfg: dict[str, Any]) -> str:
    variant = cfg.get("plant_variant", "fast")
    if variant == "fast":
        return "the default (fast) twin"
    return (f"the {variant} twin (docs/twin.md: the default twin with the bench's signal chain "
            "of that variant)")


def _lags_words(meta: dict[str, Any]) -> str:
    metrics = (meta.get("control_model") or {}).get("metrics") or {}
    sel = metrics.get("lag_selection")
    if not isinstance(sel, dict):
        lags = (meta.get("config") or {}).get("ident_lags") or ["—"]
        return f"n_u = n_y = {lags[0]}"
    scores = ", ".join(f"{k}: {_f(v, 4)} N" for k, v in sel["validation_multi_step_rmse_N"].items())
    return (f"n_u = n_y = {sel['chosen']}, chosen among {', '.join(map(str, sel['candidates']))} "
            f"by the {sel['criterion']} ({scores})")


def _table1_blocks(t1: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Table I and Fig. 7 — predictive models")]
    if _status(t1):
        return out + [("p", _status(t1))]
    paper = {r["model"]: r for r in t1["paper"]["rows"]}
    labels = t1.get("paper_labels", {})
    rows = []
    for r in t1["rows"]:
        p = paper.get(labels.get(r["model"], ""), {})
        if r.get("status"):
            rows.append([r["model"].upper(), r["status"], "—", "—", _f(p.get("rmse_N")),
                         _f(p.get("running_time_s"))])
            continue
        rows.append([
            r.get("label", r["model"].upper()), _f(r.get("rmse_N"), 4), _f(r.get("fit_time_s"), 3),
            _f(r.get("predict_time_s"), 4), _f(p.get("rmse_N")), _f(p.get("running_time_s"))])
    out.append(("table", ["model", "test RMSE (N)", "fit time (s)", "predict time (s)",
                          "paper RMSE (N)", "paper running time (s)"], rows))
    ident = t1.get("identification", {})
    nn = t1["rows"][0]
    out.append(("p", (
        f"One-step test RMSE of the NN {_f(nn.get('rmse_N'), 4)} N (paper 0.048 N) on "
        f"{t1['n_samples']} pulse-train samples (80 % training, 20 % test); its "
        f"{_f(ident.get('multi_step_rmse_N', {}).get('horizon_steps'), 0)}-step prediction "
        f"{_f(nn.get('multi_step_rmse_N'), 4)} N and free run {_f(nn.get('free_run_rmse_N'), 4)} N. "
        "The paper's running time column is the prediction time; ours gives fit and prediction "
        "of the whole test split separately. Rows the identification package does not offer "
        "are marked.")))
    out.append(("img", "fig7_identification.png", "Fig. 7: test data and one-step predictions"))
    return out


def _grid_table(cells: list[dict[str, Any]], key: str, ms: list[int], ps: list[int],
                digits: int, stable_key: str | None) -> tuple[list[str], list[list[str]]]:
    by = {(c["M"], c["P"]): c for c in cells}
    rows = []
    for m in ms:
        row = [str(m)]
        for p in ps:
            c = by.get((m, p))
            if c is None or m > p:
                row.append("")
            elif stable_key and not c.get(stable_key, True):
                row.append("–")
            else:
                row.append(_f(c.get(key), digits))
        rows.append(row)
    return ["M \\ P", *[str(p) for p in ps]], rows


# Each section's prose is an f-string paragraph of its figures; the paragraphs are alike in
# shape (a duplicated-code report pairs some), not in what they say.
def _table2_blocks(t2: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Table II — mean RMSE over M × P")]
    if _status(t2):
        return out + [("p", _status(t2)), ("p", f"Criterion: {t2.get('criterion', '')}")]
    best = t2.get("best") or {}
    chosen = t2.get("paper_choice", {})
    out.append(("p", (
        f"Controller `{t2['controller']}` on the {plots.twin_name(t2, simulation=True)}; each cell is the mean of the "
        f"average RMSE of the two ends over the step, ramp and sine references. {t2['n_unstable']} of "
        f"{len(t2['cells'])} cells are unstable. Best stable cell: M = {best.get('M', '—')}, "
        f"P = {best.get('P', '—')} ({_f(best.get('mean_rmse_N'), 4)} N); the paper's choice "
        f"M = 2, P = 7: {_f(chosen.get('mean_rmse_N'), 4)} N here, 0.85 N in the paper.")))
    out.append(("p", f"Instability criterion: {t2['criterion']}"))
    out.append(("img", "table2_heatmap.png", "Table II as heat maps, ours and the paper's"))
    hdr, rows = _grid_table(t2["cells"], "mean_rmse_N", t2["M"], t2["P"], 3, "stable")
    out.append(("p", "Ours (N; '–' unstable):"))
    out.append(("table", hdr, rows))
    pcells = []
    for m_s, row in t2["paper"]["rows_from_P_equals_M_rmse_N"].items():
        for i, v in enumerate(row):
            pcells.append({"M": int(m_s), "P": int(m_s) + i, "v": v, "stable": v is not None})
    hdr, rows = _grid_table(pcells, "v", list(range(1, 11)), list(range(1, 21)), 2, "stable")
    out.append(("p", "Paper (N; '–' not stable):"))
    out.append(("table", hdr, rows))
    return out


def _table3_blocks(t3: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Table III — overshoot and rise time for λ")]
    if _status(t3):
        return out + [("p", _status(t3))]
    rows = []
    for r in t3["rows"]:
        rows.append([_f(r["lambda"], 2), _f(r.get("overshoot_pct"), 2, "%"),
                     _f(r.get("rise_time_ms"), 1, "ms"),
                     _pair(r.get("time_to_90_ms_per_end"), 0),
                     _f(r.get("paper_overshoot_pct"), 2, "%"),
                     _f(r.get("paper_rise_time_ms"), 0, "ms")])
    out.append(("table", ["λ", "overshoot", "rise time 10-90 %", "reference step to 90 % (ms, in/out)",
                          "paper overshoot", "paper rise time"], rows))
    out.append(("p", (
        f"Step {t3['step_N'][0]:g} → {t3['step_N'][1]:g} N at both ends, `{t3['controller']}`, "
        f"{plots.twin_name(t3, simulation=True)}; the mean of the two ends (docs/twin.md gives "
        "the twin's dynamics); a negative time to 90 % means the MPC, previewing the reference, "
        "got there before the step.")))
    out.append(("img", "table3_steps.png", "Step responses for each λ"))
    return out


def _fig8_blocks(f8: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Fig. 8 — update laws under a model mismatch")]
    titles = plots.fig8_titles(f8)
    findings = f8["paper"]["findings"]
    rows = []
    for law, v in f8["laws"].items():
        pf = findings.get("biases_only" if law.startswith("biases") else law, "")
        if v.get("status"):
            rows.append([titles.get(law, law), v.get("controller", ""), v["status"], "—", "—", pf])
            continue
        if "stable" in v:
            verdict = "yes" if v["stable"] else "no (" + "; ".join(v["unstable_reasons"]) + ")"
        else:
            verdict = "finite" if v.get("finite") else "no (" + str(v.get("diverged", "")) + ")"
        rows.append([titles.get(law, law), f"`{v['controller']}`", _pair(v.get("rmse_N")),
                     _pair(v.get("steady_state_error_N")), verdict, pf])
    plant = ", ".join(f"{k} = {v}" for k, v in f8["plant"].items())
    out.append(("table", ["update law", "controller", "RMSE in/out (N)",
                          "steady-state error in/out (N)", "stable (Table II criterion)",
                          "paper"], rows))
    out.append(("p", f"Constant {f8['level_N']:g} N on the "
                     f"{plots.twin_name(f8, simulation=True)} with {plant}."))
    out.append(("img", "fig8_update_laws.png", "Fig. 8: the update laws"))
    return out


def _line_width_blocks(t4: dict[str, Any], refs: list[str]) -> list[Block]:
    """The line-width deviation the true force prints, per controller and reference (none where
    the results have none)."""
    rows = []
    for c, row in t4["rmse"].items():
        if row.get("status"):
            continue
        cells = [row.get(r, {}).get("line_width_deviation_um") for r in refs]
        if any(v is not None for v in cells):
            rows.append([_label(c), *[_pair(v, 3) for v in cells]])
    if not rows:
        return []
    return [("p", (
        "The line width the true contact force prints, by Table V's fit (docs/reproduce.md, "
        "\"The width a contact force prints\"): the RMS deviation from the width at the set "
        "point, µm (inner / outer), mean over the seeds. Reported, not judged: at 15 N a 1 N "
        "error prints about 0.1 µm.")),
        ("table", ["controller", *refs], rows)]


def _table4_blocks(t4: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Table IV and Figs. 9–11 — controllers on step, ramp and sine")]
    paper = t4["paper"]["rmse_N"]
    refs = list(TABLE4_REFERENCES)
    rows = []
    for c, row in t4["rmse"].items():
        if row.get("status"):
            rows.append([_label(c), *([row["status"]] * 3), *["—"] * 3])
            continue
        cells = []
        for r in refs:
            v = row.get(r, {})
            spread = (v.get("spread") or {}).get("rmse_mean_N")
            cells.append(f"{_f(v.get('rmse_mean_N'), 4)}"
                         + (f" ± {_f(spread, 4)}" if spread is not None else "")
                         + f" ({_pair(v.get('rmse_N'), 3)})"
                         if v.get("rmse_mean_N") is not None else "—")
        p = paper.get(c, {})
        rows.append([_label(c), *cells, *[_f(p.get(r), 4) for r in refs]])
    out.append(("table", ["controller", *refs, *(f"paper {r}" for r in refs)], rows))
    n_seeds = t4.get("n_seeds")
    if n_seeds:
        out.append(("p", (
            f"Each cell is the mean over {n_seeds} twin seed{'s' if n_seeds != 1 else ''} "
            "(noise and runout phases), the same seeds for every controller, ± the standard "
            "deviation over them; the verdict below compares the controllers seed by seed "
            "(\"better\": the mean paired difference above twice its standard deviation and "
            "better in at least 80 % of the seeds; `flexmpc.sim.paired`).")))
    if t4.get("margin_row") in t4["rmse"]:
        out.append(("p", (
            f"{_label('adaptive')} is the paper's controller on the paper's cost (4) "
            "(lambda = 0.1), as every baseline here, none of which keeps a delay margin; the "
            f"verdict judges it. {_label(t4['margin_row'])} is the shipped `adaptive`, which "
            "also plans for a loop one period slower (" + ", ".join(
                f"{k.replace('_', ' ')} {v:g}" for k, v in t4.get("margin_settings", {}).items())
            + ") so that one "
            "period more delay than designed does not make "
            "it ring: what that margin costs is its row's difference from the paper's "
            "controller (docs/control.md, \"Delay margin\").")))
    true_rows = []
    for c, row in t4["rmse"].items():
        if row.get("status"):
            continue
        true_rows.append([_label(c), *[_pair(row.get(r, {}).get("rmse_true_force_N")) for r in refs]])
    out.append(("p", (
        f"RMSE (N) of the measured force on the {plots.twin_name(t4)}: the mean of the two "
        "ends' RMSEs, and in brackets inner / outer. The load cells also carry the web-wrap "
        "load of the tension ripple (and, on the calibrated twin, their signal chain's filter); "
        "against the twin's true contact force the RMSE (inner / outer) is:")))
    out.append(("table", ["controller", *refs], true_rows))
    over_rows = []
    for c, row in t4["rmse"].items():
        step = row.get("step", {}) if not row.get("status") else {}
        if step:
            over_rows.append([_label(c), _pair(step.get("overshoot_pct"), 1),
                              _pair(step.get("overshoot_true_force_pct"), 1)])
    out.append(("p", (
        "Overshoot on the step reference, in % of the step (inner / outer): of the measured "
        "force, which the controllers see (to the next step, Table III's figure), and of the "
        "true contact force, which the print feels: per step, its peak beyond the new set point "
        "in the step's direction within 1 s of the step, over the step's size (a down-step's "
        "undershoot alike), the mean over the steps and seeds. A controller that wins on the "
        "reading by overdriving the stamp has not won.")))
    out.append(("table", ["controller", "measured force", "true contact force"], over_rows))
    out += _line_width_blocks(t4, refs)
    base = t4.get("baselines")
    if base:
        out.append(("p", (
            f"The PID baselines' gains were tuned in closed loop by Nelder-Mead from a SIMC "
            f"start (`{base.get('command')}`, on the {base.get('plant')} twin); objective: "
            f"{base.get('objective')}. `pid-ff` adds the next reference through the inverse "
            "of the measured static gain matrix and feeds back on r(k).")))
        grows = []
        for name, e in base.get("gains", {}).items():
            g = e["gains"]
            grows.append([_label(name), _pair(g.get("kp_V_per_N"), 3),
                          _pair(g.get("ki_V_per_N_s"), 2), _pair(g.get("kd_V_s_per_N"), 4),
                          _f(e.get("score_N"), 4)])
        out.append(("table", ["baseline", "kp in/out (V/N)", "ki in/out (V/(N s))",
                              "kd in/out (V s/N)", "objective (N)"], grows))
    out.append(("img", "table4_bars.png", "Table IV, ours and the paper's"))
    for name, cap in (("fig9_step.png", "Fig. 9: step"), ("fig10_ramp.png", "Fig. 10: ramp"),
                      ("fig11_sine.png", "Fig. 11: sine")):
        out.append(("img", name, cap))
    return out


def _fig12_blocks(f12: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Fig. 12 — one revolution at 12 N and 1 mm/s")]
    rows = []
    for c, v in f12["runs"].items():
        if v.get("status"):
            rows.append([_label(c), v["status"], "—", "—", "—"])
            continue
        rows.append([_label(c), _pair(v.get("rmse_N"), 4), _pair(v.get("steady_state_error_N"), 4),
                     _f(v.get("within_bound")), "0–0.075" if c == "adaptive" else "—"])
    out.append(("table", ["controller", "RMSE in/out (N)", "mean error, last 1 s (N)",
                          "within 0.075 N", "paper RMSE (N)"], rows))
    out.append(("p", (
        f"The {plots.twin_name(f12)}, {f12['duration_s']:.1f} s (one revolution is "
        f"{f12['one_revolution_s']:.1f} s), the first {f12['skip_s']:g} s left out.")))
    out.append(("img", "fig12_one_revolution.png", "Fig. 12: force over the run"))
    return out


def _fig13_blocks(f13: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Fig. 13 — pressure film")]
    pv = f13["paper"]["inner_outer_difference_MPa"]
    rows = []
    conditions = [("nominal", f13["maps"])]
    if isinstance(f13.get("mismatch"), dict):
        conditions.append(("mismatched", f13["mismatch"].get("maps", {})))
    for cond, maps in conditions:
        for c, v in maps.items():
            if v.get("status"):
                rows.append([_label(c), cond, v["status"], "—", "—", "—", _f(pv.get(c), 4)])
                continue
            rows.append([_label(c), cond, _pair(v.get("steady_state_error_N"), 3),
                         _f(v["inner_mean_MPa"], 4), _f(v["outer_mean_MPa"], 4),
                         _f(v["abs_difference_MPa"], 4), _f(pv.get(c), 4)])
    out.append(("table", ["controller", "twin", "force error in/out, last 1 s (N)",
                          "inner mean (MPa)", "outer mean (MPa)", "difference (MPa)",
                          "paper difference (MPa)"], rows))
    out.append(("p", (
        "The twin's pressure of each of its 8 strips across the 88.9 mm width, recorded along "
        "the printed length of the Fig. 12 runs, drawn on one colour scale fitted to the "
        "pressures of the maps (the colour bar states it beside the paper's film range, "
        f"{_film_range(f13)} MPa). Inner portion: the half of the width "
        "nearer the inner flexure. On the nominal twin the identified model is accurate, so "
        "both controllers balance the ends; the paper's machine differed from its model, so "
        "the print is repeated on the twin with the model mismatch of Fig. 8 ("
        + ", ".join(f"{k} = {v}" for k, v in f13.get("mismatch", {}).get("plant", {}).items())
        + ").")))
    out.append(("img", "fig13_pressure_film.png", "Fig. 13: pressure maps"))
    return out


def _film_range(f13: dict[str, Any]) -> str:
    lo, hi = f13.get("film_range_MPa") or plots.FILM_RANGE_MPA
    return f"{lo:g}–{hi:g}"


def _table5_blocks(t5: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Table V — printed line width")]
    paper = t5["paper"]
    conditions = [("nominal twin", t5["rows"])]
    if isinstance(t5.get("mismatch"), dict):
        conditions.append(("mismatched twin", t5["mismatch"].get("rows", {})))
    header = ["portion"]
    for cond, _ in conditions:
        header += [f"adaptive, {cond} (µm)", f"standard, {cond} (µm)"]
    header.append("paper, adaptive (µm)")
    rows = []
    for portion in ("inner", "outer"):
        row = [portion]
        for _, rr in conditions:
            for c in ("adaptive", "nnmpc"):
                v = rr.get(c, {})
                row.append("—" if v.get("status") or portion not in v else
                           f"{_f(v[portion]['mean_um'], 2)} ± {_f(v[portion]['std_um'], 2)}")
        row.append(f"{paper[portion]['mean_um']:.2f} ± {paper[portion]['std_um']:.2f}")
        rows.append(row)
    diff = ["outer − inner"]
    for _, rr in conditions:
        diff += [_f(rr.get(c, {}).get("difference_um"), 2) for c in ("adaptive", "nnmpc")]
    diff.append(_f(paper["outer"]["mean_um"] - paper["inner"]["mean_um"], 2))
    rows.append(diff)
    out.append(("table", header, rows))
    m = t5["model"]
    nom = t5.get("nominal") or {}
    plant = ", ".join(f"{k} = {v}" for k, v in t5.get("mismatch", {}).get("plant", {}).items())
    out.append(("p", (
        f"15 N per end at 1 mm/s for {_f(t5.get('duration_s'), 1, 's')} (the 88.9 mm pattern), "
        f"on the default twin and on the twin with the Fig. 8 mismatch ({plant}). "
        f"Model: w = w0 + S (p − p0), w0 = {m['w0_um']:g} µm, p0 = {_f(nom.get('p0_MPa'), 4)} MPa "
        f"(mean pressure of the disturbance-free twin at 15 N per end), "
        f"S = {m['sensitivity_um_per_MPa']:.1f} µm/MPa ({m['derivation']}); "
        f"std = sqrt(σ0² + S² var p), σ0 = {m['sigma0_um']:g} µm. The paper's adaptive row is "
        "what S and σ0 were derived from, so only the twin's pressures behind the rows are "
        "predictions (docs/reproduce.md).")))
    return out


def _table6_blocks(t6: dict[str, Any], t7: dict[str, Any], meta: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Tables VI and VII — computation time")]
    if _status(t6):
        out.append(("p", _status(t6)))
    else:
        cell = next((c for c in t6["cells"] if c["M"] == 2 and c["P"] == 7), None)
        plat = meta.get("platform", {})
        out.append(("p", (
            f"Median step time of `{t6['controller']}` with {t6['iterations']} gradient "
            f"iterations, {t6['steps_per_cell']} steps per cell, on this machine "
            f"({plat.get('processor', '?')}, Python {plat.get('python', '?')}); the paper's on "
            f"an Intel Atom E3940 at 1.6 GHz. M = 2, P = 7: "
            f"{_f(cell.get('median_ms') if cell else None, 3)} ms here, 4.22 ms in Table VI "
            f"(4 ms in the text). The paper's times are {_f(t6.get('paper_over_ours_median'), 1)}× "
            "ours (median over the cells).")))
        hdr, rows = _grid_table(t6["cells"], "median_ms", t6["M"], t6["P"], 3, None)
        out.append(("p", "Ours (ms):"))
        out.append(("table", hdr, rows))
        out.append(("img", "table6_timing.png", "Table VI, ours and the paper's"))
    if _status(t7):
        out.append(("p", f"Table VII: {_status(t7)}"))
        return out
    pp = t7["paper"]["percent"]
    ours = t7["percent"]
    rows = [["gradient calculation", _f(ours["gradient"], 1), _f(pp["gradient"], 0)],
            ["prediction", _f(ours["prediction"], 1), _f(pp["prediction"], 0)],
            ["misc.", _f(ours["misc"], 1), "<1"]]
    out.append(("table", ["routine (M = 2, P = 7)", "ours (%)", "paper (%)"], rows))
    out.append(("p", (
        f"From the compiled kernels, called from compiled loops: one rollout "
        f"{_f(t7['rollout_us'], 2)} µs, one cost and gradient {_f(t7['cost_grad_us'], 2)} µs, "
        f"one solve of {t7['iterations']} iterations {_f(t7.get('solve_us'), 1)} µs, one "
        f"controller step {_f(t7['step_median_us'], 1)} µs (median in closed loop). The solve is "
        "split between prediction and gradient in the ratio of rollout to cost-and-gradient; "
        "misc. is the step less the solve (scaling, bias update, bookkeeping). The gradient here "
        "is backpropagation (one backward sweep per iteration), far cheaper relative to the "
        "prediction than the paper's.")))
    return out


def _mc_blocks(mc: dict[str, Any]) -> list[Block]:
    out: list[Block] = [("h2", "Beyond the paper — Monte Carlo over plant variants")]
    ranges = ", ".join(f"{k} {v['low']:g}–{v['high']:g}" for k, v in mc["ranges"].items())
    rows = []
    for c, v in mc["controllers"].items():
        if not v.get("n"):
            rows.append([_label(c), "0", "—", "—", "—", "—"])
            continue
        rows.append([_label(c), str(v["n"]), _f(v["median_N"], 4), _f(v["p90_N"], 4),
                     _f(v["max_N"], 4), f"{100 * v['share_within_bound']:.0f} %"])
    out.append(("table", ["controller", "draws", "median RMSE (N)", "90th percentile (N)",
                          "worst (N)", "within 0.075 N"], rows))
    out.append(("p", (
        f"{len(mc['draws'])} draws, uniform in {ranges}; constant {mc['level_N']:g} N for "
        f"{mc['duration_s']:g} s each, the model identified on the nominal "
        f"{plots.twin_name(mc)}; the RMSE of "
        "the worse end of each run.")))
    sw = mc["speed_sweep"]
    srows = [[_f(r["web_speed_mm_per_s"], 1), _pair(r.get("rmse_N"), 4), _f(r["within_bound"])]
             for r in sw["runs"]]
    out.append(("table", ["web speed (mm/s)", "RMSE in/out (N)", "within 0.075 N"], srows))
    lim = sw.get("highest_speed_within_bound_mm_per_s")
    out.append(("p", (
        f"`{sw['controller']}` on the nominal {plots.twin_name(mc)}, {sw['duration_s']:g} s per "
        "speed: it holds "
        f"0.075 N at both ends up to {_f(lim, 1, 'mm/s')} (the highest tested speed below which "
        "every tested speed holds it).")))
    out.append(("img", "monte_carlo.png", "Monte Carlo and web-speed sweep"))
    return out


def build_blocks(results: dict[str, Any]) -> list[Block]:
    """The report as blocks: ``("h1"|"h2"|"p", text)``, ``("table", header, rows)``,
    ``("img", png_name, caption)``."""
    _check_results(results, "results")
    blocks = _meta_blocks(results)
    sections: list[tuple[str, tuple[str, ...], Callable[[], list[Block]]]] = [
        ("Table I", ("table1",), lambda: _table1_blocks(results["table1"])),
        ("Table II", ("table2",), lambda: _table2_blocks(results["table2"])),
        ("Table III", ("table3",), lambda: _table3_blocks(results["table3"])),
        ("Fig. 8", ("fig8",), lambda: _fig8_blocks(results["fig8"])),
        ("Table IV", ("table4",), lambda: _table4_blocks(results["table4"])),
        ("Fig. 12", ("fig12",), lambda: _fig12_blocks(results["fig12"])),
        ("Fig. 13", ("fig13",), lambda: _fig13_blocks(results["fig13"])),
        ("Table V", ("table5",), lambda: _table5_blocks(results["table5"])),
        ("Tables VI and VII", ("table6", "table7"),
         lambda: _table6_blocks(results["table6"], results["table7"], results.get("meta", {}))),
        ("Monte Carlo", ("monte_carlo",), lambda: _mc_blocks(results["monte_carlo"])),
    ]
    for title, keys, build in sections:
        try:
            blocks += build()
        except (KeyError, TypeError, IndexError, AttributeError) as exc:
            # a part that failed leaves its section incomplete; say so instead of stopping
            blocks += [("h2", title),
                       ("p", f"This section's results are incomplete ({type(exc).__name__}: "
                             f"{exc}); see results.json.")]
        blocks += [("p", line) for key in keys if (line := _phenomenon_line(results.get(key)))]
    return blocks


def _phenomenon_line(section: Any) -> str | None:
    """The section's verdict (``phenomenon``, written by the reproduction) as one line."""
    v = section.get("phenomenon") if isinstance(section, dict) else None
    if not isinstance(v, dict) or "paper" not in v:
        return None
    verdict = {True: "appears here", False: "does not appear here"}.get(v.get("appears"),
                                                                       "could not be judged")
    line = f"**The paper's phenomenon {verdict}** ({v['paper']}): {v.get('evidence', '')}."
    if v.get("missing"):
        line += f" Missing: {v['missing']}."
    return line + " Mechanism: docs/reproduce.md."


# -------------------------------------------------------------------------------- rendering
def _md(blocks: list[Block], images: dict[str, Path]) -> str:
    lines: list[str] = []
    for b in blocks:
        kind = b[0]
        if kind == "h1":
            lines += [f"# {b[1]}", ""]
        elif kind == "h2":
            lines += [f"## {b[1]}", ""]
        elif kind == "p":
            lines += [b[1], ""]
        elif kind == "table":
            hdr, rows = b[1], b[2]
            lines.append("| " + " | ".join(h or " " for h in hdr) + " |")
            lines.append("|" + "|".join("---" for _ in hdr) + "|")
            for r in rows:
                lines.append("| " + " | ".join(str(c).replace("|", "/") for c in r) + " |")
            lines.append("")
        elif kind == "img":
            if b[1] in images:
                lines += [f"![{b[2]}]({b[1]})", ""]
            else:
                lines += [f"*({b[2]}: nothing to draw)*", ""]
    return "\n".join(lines)


def _inline(text: str) -> str:
    out = html.escape(text)
    parts = out.split("`")
    for i in range(1, len(parts), 2):
        parts[i] = f"<code>{parts[i]}</code>"
    out = "".join(parts)
    parts = out.split("**")
    for i in range(1, len(parts), 2):
        parts[i] = f"<strong>{parts[i]}</strong>"
    return "".join(parts)


_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; max-width: 1150px;
       margin: 2em auto; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { font-size: 1.6em; border-bottom: 2px solid #ddd; padding-bottom: .3em; }
h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #eee; padding-bottom: .2em; }
table { border-collapse: collapse; margin: .6em 0 1em; font-size: .86em; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #f3f3f3; }
td:first-child, th:first-child { text-align: left; }
table.grid { font-size: .7em; }
table.grid td, table.grid th { padding: 1px 4px; }
figure { margin: 1em 0; }
figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: .85em; color: #555; }
code { background: #f5f5f5; padding: 0 3px; border-radius: 3px; }
"""


def _html(blocks: list[Block], images: dict[str, Path]) -> str:
    body: list[str] = []
    title = "Reproduction report"
    for b in blocks:
        kind = b[0]
        if kind == "h1":
            title = b[1]
            body.append(f"<h1>{_inline(b[1])}</h1>")
        elif kind == "h2":
            body.append(f"<h2>{_inline(b[1])}</h2>")
        elif kind == "p":
            body.append(f"<p>{_inline(b[1])}</p>")
        elif kind == "table":
            hdr, rows = b[1], b[2]
            cls = ' class="grid"' if len(hdr) > 10 else ""
            h = "".join(f"<th>{_inline(str(x))}</th>" for x in hdr)
            r = "".join("<tr>" + "".join(f"<td>{_inline(str(c))}</td>" for c in row) + "</tr>"
                        for row in rows)
            body.append(f"<table{cls}><thead><tr>{h}</tr></thead><tbody>{r}</tbody></table>")
        elif kind == "img":
            path = images.get(b[1])
            if path is None:
                body.append(f"<p><em>({_inline(b[2])}: nothing to draw)</em></p>")
                continue
            data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
            body.append(f'<figure><img alt="{html.escape(b[2])}" '
                        f'src="data:image/png;base64,{data}"><figcaption>{_inline(b[2])}'
                        "</figcaption></figure>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def write_report(results: dict[str, Any], out_dir: str | Path) -> dict[str, Path]:
    """Draw the figures and write ``report.md`` and ``report.html`` under ``out_dir``.

    Parameters
    ----------
    results : dict
        The results of a reproduction (every key of :data:`REQUIRED_KEYS`).
    out_dir : path
        Created if missing.

    Returns
    -------
    dict
        ``{"report.md": path, "report.html": path, <png name>: path, ...}`` (PNGs only for the
        figures that had something to draw).

    Raises
    ------
    InputError
        If ``results`` lacks a section.
    """
    _check_results(results, "results")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    images: dict[str, Path] = {}
    for name, (key, fn, args) in FIGURES.items():
        section = results.get(key)
        if not isinstance(section, dict):
            continue
        try:
            path = fn(section, out / name, *args)
        except (KeyError, TypeError, IndexError, AttributeError, ValueError):
            # an incomplete section draws nothing; its text says so
            # lazy: matplotlib is slow to import (and the backend is set first)
            import matplotlib.pyplot as plt

            plt.close("all")
            continue
        if path is not None:
            images[name] = Path(path)
    blocks = build_blocks(results)
    md_path, html_path = out / "report.md", out / "report.html"
    with atomic_open(md_path, "w", encoding="utf-8") as fh:
        fh.write(_md(blocks, images))
    with atomic_open(html_path, "w", encoding="utf-8") as fh:
        fh.write(_html(blocks, images))
    return {"report.md": md_path, "report.html": html_path, **images}


def render_report(blocks: list[Block], images: dict[str, Path], out_dir: str | Path) -> dict[str, Path]:
    """Write ``blocks`` as ``report.md`` and a self-contained ``report.html`` under ``out_dir``.

    Parameters
    ----------
    blocks : list of tuple
        ``("h1" | "h2" | "p", text)``, ``("table", header, rows)`` or ``("img", name, caption)``.
    images : dict
        PNG name (as in the ``img`` blocks, relative to ``out_dir``) -> path.
    out_dir : path

    Returns
    -------
    dict
        ``{"report.md": path, "report.html": path}``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"report.md": out / "report.md", "report.html": out / "report.html"}
    with atomic_open(paths["report.md"], "w", encoding="utf-8") as fh:
        fh.write(_md(blocks, images))
    with atomic_open(paths["report.html"], "w", encoding="utf-8") as fh:
        fh.write(_html(blocks, images))
    return paths
