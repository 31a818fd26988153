"""Does the paper's phenomenon appear here?  One verdict per table and figure, from the results.

Each judge reads one or two sections of ``results.json`` (never simulates) and returns the
paper's phenomenon in words, whether it ``appears`` on this run's twin, the measured evidence,
and, where it does not appear, the part of the phenomenon that is missing.  The thresholds are
stated in :data:`THRESHOLDS`; docs/reproduce.md gives the mechanism behind each verdict.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from flexmpc._paper import TABLE4_REFERENCES
from flexmpc.sim.paired import MIN_WIN_SHARE, SPREADS, paired_verdict
from flexmpc.sim.seed_cells import per_seed_values

__all__ = ["THRESHOLDS", "judge_all", "PHENOMENA", "TABLE4_BASELINES"]

#: The baselines Table IV's verdict compares ``adaptive`` with, each by the paired rule.
TABLE4_BASELINES: tuple[str, ...] = ("pid", "pid-ff", "nnmpc", "robust")

#: The numbers the verdicts use.
THRESHOLDS: dict[str, float] = {
    # Table III: the paper's overshoot stays below this, %
    "table3_overshoot_pct": 1.0,
    # Table III: a rise time within this share of the paper's counts as "its magnitude"
    "table3_rise_time_tolerance": 0.25,
    # Fig. 8: a steady-state error above this is an offset, N
    "fig8_offset_N": 0.1,
    # Fig. 8: the update removes the offset when the error left is below this, N
    "fig8_removed_N": 0.02,
    # Fig. 8: an update law "loses the reference" when its error exceeds this, N
    "fig8_lost_N": 0.5,
    # Fig. 12: the paper's bound on the RMSE over one revolution, N
    "fig12_bound_N": 0.075,
    # Fig. 13 / Table V: the standard MPC's imbalance is at least this many times the adaptive
    # one's (the paper shows about 10x; a smaller reduction is reported as "weaker")
    "imbalance_ratio": 5.0,
    # Table VII: the gradient's share of the step the paper found dominant, %
    "table7_gradient_pct": 50.0,
}

#: The paper's phenomenon per section, in words.
PHENOMENA: dict[str, str] = {
    "table1": "the NN predicts the force better than ARX, GP, GMM and MSVR (lowest one-step "
              "test RMSE)",
    "table2": "some horizons are unstable (P = 1, and long P at small M), and M = 2, P = 7 "
              "is where the improvement stops",
    "table3": "a larger input-move weight λ gives a slower rise (40 / 50 / 65 ms) with "
              "overshoot below 1 %",
    "fig8": "under a model mismatch, no update leaves an offset, updating every weight loses "
            "the reference, and the bias update removes the offset",
    "table4": "the adaptive NN-MPC tracks step, ramp and sine better than PID, standard and "
              "robust NN-MPC",
    "fig12": "the adaptive NN-MPC holds 12 N within 0-0.075 N RMSE over one revolution",
    "fig13": "the standard NN-MPC presses the two halves of the width unevenly; the adaptive "
             "one evens them out (0.088 vs 0.008 MPa)",
    "table5": "the adaptive NN-MPC prints the inner and outer lines nearly alike in width",
    "table6": "the step time grows with the horizons M and P",
    "table7": "the gradient computation takes most of the step (96 %)",
    "monte_carlo": "(beyond the paper) the adaptive NN-MPC holds 0.075 N on every plant "
                   "variant drawn",
}

Verdict = dict[str, Any]


def _v(key: str, appears: bool | None, evidence: str, missing: str = "") -> Verdict:
    out: Verdict = {"paper": PHENOMENA[key], "appears": appears, "evidence": evidence}
    if appears is False and missing:
        out["missing"] = missing
    return out


def _num(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def _table1(r: dict[str, Any]) -> Verdict:
    rows = {row["model"]: _num(row.get("rmse_N")) for row in r["table1"]["rows"]}
    nn = rows.get("nn", float("nan"))
    others = {k: v for k, v in rows.items() if k != "nn" and np.isfinite(v)}
    best = min(others, key=others.get) if others else None
    ev = f"NN {nn:.4f} N; " + ", ".join(f"{k} {v:.4f} N" for k, v in others.items())
    if best is None or not np.isfinite(nn):
        return _v("table1", None, ev)
    ok = nn <= others[best]
    return _v("table1", ok, ev, f"{best} predicts better ({others[best]:.4f} N)")


def _table2(r: dict[str, Any]) -> Verdict:
    t2 = r["table2"]
    n_bad, n = int(t2.get("n_unstable", 0)), len(t2["cells"])
    best, chosen = t2.get("best", {}), t2.get("paper_choice", {})
    bad = [f"M = {c['M']}, P = {c['P']}" for c in t2["cells"] if not c.get("stable", True)]
    where = f" ({'; '.join(bad[:6])}{'; ...' if len(bad) > 6 else ''})" if bad else ""
    ev = (f"{n_bad} of {n} cells unstable{where}; best M = {best.get('M')}, P = {best.get('P')} "
          f"({_num(best.get('mean_rmse_N')):.4f} N); M = 2, P = 7: "
          f"{_num(chosen.get('mean_rmse_N')):.4f} N")
    return _v("table2", n_bad > 0, ev, "no cell is unstable")


def _table3(r: dict[str, Any]) -> Verdict:
    rows = sorted(r["table3"]["rows"], key=lambda row: row["lambda"])
    rise = [_num(row.get("rise_time_ms")) for row in rows]
    over = [_num(row.get("overshoot_pct")) for row in rows]
    paper = [_num(row.get("paper_rise_time_ms")) for row in rows]
    tol = THRESHOLDS["table3_rise_time_tolerance"]
    grows = all(b > a for a, b in zip(rise, rise[1:], strict=False))
    small = all(o < THRESHOLDS["table3_overshoot_pct"] for o in over)
    near = all(abs(x - p) <= tol * p for x, p in zip(rise, paper, strict=True))
    ev = ("rise " + " / ".join(f"{x:.1f}" for x in rise) + " ms (paper "
          + " / ".join(f"{p:g}" for p in paper) + "), overshoot "
          + " / ".join(f"{o:.2f}" for o in over) + " %")
    missing = [m for m, ok in ((f"the rise times are not within ±{tol:.0%} of the paper's",
                                near), ("the overshoot is not below 1 %", small),
                               ("the rise time does not grow with λ", grows)) if not ok]
    return _v("table3", grows and small and near, ev, "; ".join(missing))


def _fig8(r: dict[str, Any]) -> Verdict:
    laws = r["fig8"]["laws"]

    def err(name: str) -> float:
        law = laws.get(name, {})
        if law.get("status") or not law.get("finite", False):
            return float("inf")
        e = max(abs(_num(v)) for v in law.get("steady_state_error_N", [np.inf]))
        return e if law.get("stable", True) else float("inf")

    none, full, bias = err("none"), err("weights_and_biases"), err("biases_only")
    paper_gain = err("biases_only_paper")
    ev = (f"worst steady-state error: no update {none:.3f} N, every weight {full:.3g} N, "
          f"the paper's bias update (gain 1) {paper_gain:.3g} N, the shipped one {bias:.4f} N "
          "(inf: unstable or lost)")
    parts = (("no update leaves no offset", none > THRESHOLDS["fig8_offset_N"]),
             ("updating every weight keeps the reference", full > THRESHOLDS["fig8_lost_N"]),
             ("the bias update does not remove the offset", bias < THRESHOLDS["fig8_removed_N"]))
    return _v("fig8", all(ok for _, ok in parts), ev,
              "; ".join(m for m, ok in parts if not ok))


def _table4(r: dict[str, Any]) -> Verdict:
    """The paired rule (:func:`~flexmpc.sim.paired.paired_verdict`) on each reference's
    per-seed ``rmse_mean_N``: adaptive must be "better" than every baseline on every
    reference."""
    rm = r["table4"]["rmse"]
    refs = TABLE4_REFERENCES
    baselines = [c for c in TABLE4_BASELINES if c in rm and not rm[c].get("status")]
    if "adaptive" not in rm or rm["adaptive"].get("status") or not baselines:
        return _v("table4", None, "adaptive or every baseline missing")
    lost, ev = [], []
    n_seeds = 0
    for ref in refs:
        cell = rm["adaptive"].get(ref, {})
        a = per_seed_values(cell, "rmse_mean_N")
        n_seeds = max(n_seeds, len(a))
        if cell.get("status") or any(v is None for v in a):
            ev.append(f"{ref}: adaptive has no finite RMSE on every seed")
            lost.append(f"adaptive did not run on the {ref} on every seed")
            continue
        judged = []
        for c in baselines:
            b = per_seed_values(rm[c].get(ref, {}), "rmse_mean_N")
            if len(b) != len(a) or any(v is None for v in b):
                ev.append(f"{ref}: {c} not compared (no finite RMSE on every seed)")
                continue
            judged.append((c, paired_verdict(a, b), _num(rm[c][ref].get("rmse_mean_N"))))
        if not judged:
            lost.append(f"no baseline to compare with on the {ref}")
            continue
        best, _, best_mean = min(judged, key=lambda j: j[2])
        spread = (cell.get("spread") or {}).get("rmse_mean_N")
        ev.append(f"{ref}: adaptive {_num(cell.get('rmse_mean_N')):.4f} N"
                  + (f" (spread {spread:.4f})" if spread is not None else "")
                  + f", best baseline {best} {best_mean:.4f} N; "
                  + ", ".join(f"{v['verdict']} than {c}" if v["verdict"] != "not distinguishable"
                              else f"{v['verdict']} from {c}" for c, v, _ in judged))
        for c, v, _ in judged:
            if v["verdict"] != "better":
                sd = v["std_difference"]
                lost.append(f"{ref}: {v['verdict']} {'than' if v['verdict'] == 'worse' else 'from'}"
                            f" {c} (paired difference {v['mean_difference']:+.4f} N"
                            + (f" ± {sd:.4f}" if sd is not None else "")
                            + f", adaptive lower in {v['wins']} of {v['n_seeds']} seeds)")
    ev.insert(0, f"over {n_seeds} paired twin seed{'s' if n_seeds != 1 else ''} (better: mean "
                 f"paired difference above {SPREADS:g} of its standard deviations and lower in "
                 f"at least {MIN_WIN_SHARE:.0%} of the seeds)")
    margin = rm.get(r["table4"].get("margin_row") or "", {})
    if margin and not margin.get("status"):
        # the shipped default beside the paper's controller: what its delay margin costs
        ev.append("the default adaptive with its delay margin (not judged): " + ", ".join(
            f"{ref} {_num(margin.get(ref, {}).get('rmse_mean_N')):.4f} N" for ref in refs))
    return _v("table4", not lost, "; ".join(ev), "; ".join(lost))


def _fig12(r: dict[str, Any]) -> Verdict:
    run = r["fig12"]["runs"].get("adaptive", {})
    rmse = [_num(v) for v in run.get("rmse_N", [np.nan, np.nan])]
    bound = THRESHOLDS["fig12_bound_N"]
    ok = all(v <= bound for v in rmse)
    return _v("fig12", ok if all(np.isfinite(rmse)) else None,
              f"adaptive {rmse[0]:.4f} / {rmse[1]:.4f} N over {r['fig12']['duration_s']:.1f} s",
              f"an end exceeds {bound} N")


def _imbalance(maps: dict[str, Any], key: str) -> tuple[float, float]:
    return (_num(maps.get("nnmpc", {}).get(key)), _num(maps.get("adaptive", {}).get(key)))


def _fig13(r: dict[str, Any]) -> Verdict:
    std, ada = _imbalance(r["fig13"].get("mismatch", {}).get("maps", {}), "abs_difference_MPa")
    ok = _reduced(std, ada)
    return _v("fig13", ok if np.isfinite(std + ada) else None,
              f"mismatched twin: standard {std:.4f} MPa, adaptive {ada:.4f} MPa",
              _weaker(std, ada))


def _table5(r: dict[str, Any]) -> Verdict:
    std, ada = _imbalance(r["table5"].get("mismatch", {}).get("rows", {}), "difference_um")
    std, ada = abs(std), abs(ada)
    ok = _reduced(std, ada)
    return _v("table5", ok if np.isfinite(std + ada) else None,
              f"mismatched twin, |outer - inner| width: standard {std:.2f} µm, adaptive "
              f"{ada:.2f} µm", _weaker(std, ada))


def _reduced(standard: float, adaptive: float) -> bool:
    """The adaptive MPC's imbalance is at most 1 / ``imbalance_ratio`` of the standard one's
    (and the standard one has some)."""
    return bool(standard > 0 and standard >= THRESHOLDS["imbalance_ratio"] * adaptive)


def _weaker(standard: float, adaptive: float) -> str:
    """The "missing" text of a reduction short of ``imbalance_ratio``: ``weaker: Nx``."""
    ratio = THRESHOLDS["imbalance_ratio"]
    if not standard > 0:
        return "the standard MPC shows no imbalance to reduce"
    got = standard / adaptive if adaptive > 0 else float("inf")
    return f"weaker: {got:.1f}x, where at least {ratio:g}x counts (the paper shows about 10x)"


def _table6(r: dict[str, Any]) -> Verdict:
    cells = [c for c in r["table6"]["cells"] if c.get("median_ms") is not None]
    if len(cells) < 3:
        return _v("table6", None, "too few cells")
    size = np.array([c["M"] * c["P"] for c in cells], dtype=float)
    ms = np.array([c["median_ms"] for c in cells], dtype=float)
    rank = np.corrcoef(np.argsort(np.argsort(size)), np.argsort(np.argsort(ms)))[0, 1]
    small, large = cells[int(np.argmin(size))], cells[int(np.argmax(size))]
    ok = rank > 0.5 and large["median_ms"] > small["median_ms"]
    return _v("table6", ok, f"rank correlation of step time with M·P {rank:.2f}; "
              f"M = {small['M']}, P = {small['P']}: {small['median_ms']:.3f} ms, "
              f"M = {large['M']}, P = {large['P']}: {large['median_ms']:.3f} ms",
              "the step time does not grow with the horizons")


def _table7(r: dict[str, Any]) -> Verdict:
    pct = r["table7"]["percent"]
    g = _num(pct.get("gradient"))
    return _v("table7", g > THRESHOLDS["table7_gradient_pct"],
              f"gradient {g:.1f} %, prediction {_num(pct.get('prediction')):.1f} %, misc. "
              f"{_num(pct.get('misc')):.1f} %", "the gradient is not most of the step")


def _monte_carlo(r: dict[str, Any]) -> Verdict:
    c = r["monte_carlo"]["controllers"].get("adaptive", {})
    if not c.get("n"):
        return _v("monte_carlo", None, "adaptive not run")
    share = _num(c.get("share_within_bound"))
    return _v("monte_carlo", share >= 1.0,
              f"adaptive: median {_num(c.get('median_N')):.4f} N, worst {_num(c.get('max_N')):.4f}"
              f" N, {100 * share:.0f} % of {c['n']} draws within 0.075 N",
              "some draws exceed 0.075 N")


_JUDGES: dict[str, Callable[[dict[str, Any]], Verdict]] = {
    "table1": _table1, "table2": _table2, "table3": _table3, "fig8": _fig8, "table4": _table4,
    "fig12": _fig12, "fig13": _fig13, "table5": _table5, "table6": _table6, "table7": _table7,
    "monte_carlo": _monte_carlo,
}


def judge_all(results: dict[str, Any]) -> dict[str, Verdict]:
    """The verdict of every section of ``results`` (a section that failed: ``appears`` None).

    Returns
    -------
    dict
        ``{section: {"paper", "appears" (bool or None), "evidence", "missing"?}}``.
    """
    out: dict[str, Verdict] = {}
    for key, judge in _JUDGES.items():
        try:
            out[key] = judge(results)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            out[key] = _v(key, None, f"not judged: the section is incomplete ({exc})")
    return out
