"""The story a results page opens with: which controller wins on which metric, the paper's
values beside ours, and why the controllers that fall behind do.

Used by ``flexmpc demo`` (its report, ``summary.json`` and what it prints) and by the
reproduction's report.  Every number is taken from the results and every choice of words is
made by a rule on them (the rules' thresholds are :data:`TIE_FRACTION` and
:data:`BEHIND_RATIO`, stated in the text where used); the mechanisms (:data:`MECHANISMS`) are
those measured in docs/control.md and docs/reproduce.md, and each is said only where the results
show what it explains.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from flexmpc._paper import TABLE4_REFERENCES

__all__ = [
    "REFERENCES",
    "TIE_FRACTION",
    "BEHIND_RATIO",
    "MECHANISMS",
    "MODEL_MATCHES_TWIN",
    "PAPER_LABELS",
    "table4_story",
    "phenomena_story",
    "plain",
]

#: The references of Table IV.
#: The references of Table IV (:data:`flexmpc._paper.TABLE4_REFERENCES`).
REFERENCES: tuple[str, ...] = TABLE4_REFERENCES
#: A controller within this share of the best on a metric ties with it.
TIE_FRACTION = 0.05
#: A controller above this multiple of the best on a reference has fallen behind the rest; its
#: mechanism is given.
BEHIND_RATIO = 2.0

#: Why a controller falls behind the best, one line each, from the mechanism measured in the
#: docs section named at its end.
MECHANISMS: dict[str, str] = {
    "full-update": "it updates every weight and bias from each new sample, so the network "
                   "forgets what the identification taught it and the loop drifts from the "
                   "reference, as in the paper's Fig. 8b (docs/control.md, \"Full online "
                   "update\")",
    "adaptive-paper": "Algorithm 1 literally: all of each period's one-step prediction error "
                      "goes into the output-layer bias (gain 1), so the load cell's noise enters "
                      "the model's recursion and the command (docs/control.md, \"The adaptive "
                      "default\")",
    "robust": "min-max over a box of output-bias uncertainty without adaptation: it plans for "
              "the worst corner of the box, which costs tracking where the model is accurate "
              "(docs/control.md, \"Robust MPC\")",
    "adaptive-terminal": "its terminal equalities cannot all be met on a moving reference with "
                         "two free moves per channel, and their residual pulls the plan off the "
                         "reference (docs/control.md, \"Terminal constraint\")",
    "pid": "feedback only: it acts on an error once it is measured, over the periods its "
           "integral takes, where `pid-ff` feeds the next reference forward and the MPC previews "
           "the reference over its horizon (docs/control.md, \"PID baselines\" and "
           "\"Preview\")",
    "pid-ff": "the PID with the next reference fed forward through the static gain: one sample "
              "of preview, which arrives late behind a delay and a filter (docs/control.md, "
              "\"Measured Table IV against the tuned baselines\")",
    "nnmpc": "no adaptation: an offset between the model and the plant stays as a steady-state "
             "error (docs/control.md, \"The adaptive default\")",
    "nnmpc-gn": "no adaptation: an offset between the model and the plant stays as a "
                "steady-state error (docs/control.md, \"The adaptive default\")",
    "adaptive-margin": "its cost also scores the plan one period late (its delay margin), so "
                       "it corrects more gently and moves half-way early before a step "
                       "(docs/control.md, \"The delay in the design\")",
    "constant": "open loop: a fixed command, no feedback",
}

#: Why the standard MPC ties the adaptive one here where the paper's did not.
MODEL_MATCHES_TWIN = (
    "the model identified on the twin matches the twin, so there is no model offset for the "
    "adaptation to remove; the paper's machine differed from its model (docs/reproduce.md, "
    "\"Where the twin and the paper differ\")")

#: Names of the paper's four controllers of Table IV.
PAPER_LABELS: dict[str, str] = {"pid": "PID", "nnmpc": "standard NN-MPC",
                                "robust": "robust NN-MPC", "adaptive": "adaptive NN-MPC"}

#: The shipped ``adaptive`` (its delay margin) beside the paper's controller on the paper's cost
#: (4): Table IV's rows ``adaptive-margin`` and ``adaptive``; results written before Table IV
#: had the margin row held the shipped default as ``adaptive`` and its paper-cost twin as
#: ``adaptive-gd``.
_MARGIN_PAIRS = (("adaptive-margin", "adaptive"), ("adaptive", "adaptive-gd"))


def _num(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def _mean(x: Any) -> float:
    if isinstance(x, (list, tuple)):
        vals = [_num(v) for v in x]
        return sum(vals) / len(vals) if vals and all(math.isfinite(v) for v in vals) else math.nan
    return _num(x)


def _fmt(x: float) -> str:
    """A force or an RMSE, N: to 0.1 mN, as the tables give them."""
    return f"{x:.4f}"


def _names(names: Sequence[str], more: int = 0) -> str:
    quoted = [f"`{n}`" for n in names] + ([f"{more} more"] if more else [])
    if len(quoted) <= 2:
        return " and ".join(quoted)
    return ", ".join(quoted[:-1]) + " and " + quoted[-1]


def _refs(refs: Sequence[str]) -> str:
    if len(refs) == 3 and tuple(refs) == REFERENCES:
        return "all three references"
    return "the " + " and ".join(refs)


def _ran(rows: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    return {c: r for c, r in rows.items() if isinstance(r, Mapping) and not r.get("status")}


def _metric(rows: Mapping[str, Mapping[str, Any]], ref: str, key: str) -> dict[str, float]:
    out = {}
    for c, row in rows.items():
        v = _mean((row.get(ref) or {}).get(key)) if isinstance(row.get(ref), Mapping) else math.nan
        if math.isfinite(v):
            out[c] = v
    return out


def _winner_words(values: dict[str, float], unit: str, digits: int = 4) -> str:
    best = min(values, key=values.get)
    ties = sorted((c for c, v in values.items()
                   if c != best and v <= values[best] * (1 + TIE_FRACTION)), key=values.get)
    words = f"`{best}` {values[best]:.{digits}f} {unit}"
    if ties:
        words += f" ({_names(ties[:3], max(0, len(ties) - 3))} within {TIE_FRACTION:.0%})"
    return words


def _who_wins(rows: Mapping[str, Mapping[str, Any]], refs: Sequence[str]) -> str:
    parts = []
    for key, what, unit in (("rmse_mean_N", "RMSE of the measured force (the paper's metric; "
                                            "mean of the two ends)", "N"),
                            ("rmse_true_force_N", "RMSE of the true contact force", "N")):
        per_ref = {r: _metric(rows, r, key) for r in refs}
        per_ref = {r: v for r, v in per_ref.items() if v}
        if not per_ref:
            continue
        parts.append(f"lowest {what}: " + "; ".join(
            f"{r} {_winner_words(v, unit)}" for r, v in per_ref.items()))
    over = _metric(rows, "step", "overshoot_true_force_pct") if "step" in refs else {}
    if over:
        parts.append("least overshoot of the true contact force on the step (per step, its "
                     "peak within 1 s beyond the new level, in % of the step): "
                     + _winner_words(over, "%", 1))
    width = {r: _metric(rows, r, "line_width_deviation_um") for r in refs}
    width = {r: v for r, v in width.items() if v}
    if width:
        parts.append("least line-width deviation the true force prints (Table V's fit; "
                     "reported, not judged): " + "; ".join(
                         f"{r} {_winner_words(v, 'µm', 3)}" for r, v in width.items()))
    if not parts:
        return "**Who wins.** No controller has a finite RMSE to compare."
    return "**Who wins.** " + ". ".join(p[0].upper() + p[1:] for p in parts) + "."


def _span(values: Sequence[float], digits: int = 2) -> str:
    lo, hi = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return lo if lo == hi else f"{lo}-{hi}"


def _triple(values: Sequence[float]) -> str:
    return " / ".join(_fmt(v) if math.isfinite(v) else "—" for v in values)


def _beside_paper(rows: Mapping[str, Mapping[str, Any]], paper: Mapping[str, Any],
                  refs: Sequence[str]) -> str:
    ours = {c: [_num((rows[c].get(r) or {}).get("rmse_mean_N")) for r in refs]
            for c in paper if c in rows}
    theirs = {c: [_num(paper[c].get(r)) for r in refs] for c in paper}
    lines = [f"{PAPER_LABELS.get(c, c)} (`{c}`) {_triple(ours[c])} N, paper "
             f"{_triple(theirs[c])} N" for c in paper if c in ours]
    text = (f"**Beside the paper** (Table IV, {' / '.join(refs)}, RMSE of the measured force): "
            + "; ".join(lines) + ".")
    winners = {}
    for i, r in enumerate(refs):
        for src, table in (("paper", theirs), ("ours", ours)):
            vals = {c: v[i] for c, v in table.items() if math.isfinite(v[i])}
            if vals:
                winners.setdefault(src, {}).setdefault(min(vals, key=vals.get), []).append(r)
    if winners.get("paper"):
        text += " The paper's best: " + "; ".join(
            f"`{c}` on {_refs(rr)}" for c, rr in winners["paper"].items())
        if winners.get("ours"):
            text += f"; among the same {len(ours)} here: " + "; ".join(
                f"`{c}` on {_refs(rr)}" for c, rr in winners["ours"].items())
        text += "."
    means = {src: {c: sum(v) / len(v) for c, v in table.items()
                   if v and all(math.isfinite(x) for x in v)}
             for src, table in (("ours", ours), ("paper", theirs))}
    if len(means["ours"]) >= 2 and set(means["ours"]) <= set(means["paper"]):
        order = {src: " < ".join(f"`{c}`" for c in sorted(m, key=m.get))
                 for src, m in (("ours", means["ours"]),
                                ("paper", {c: means["paper"][c] for c in means["ours"]}))}
        text += (f" Ranked by the mean over the references: here {order['ours']}, in the paper "
                 f"{order['paper']}" + (" (the same order)." if order["ours"] == order["paper"]
                                        else "."))
        ratios = [means["ours"][c] / means["paper"][c] for c in means["ours"]
                  if means["paper"][c] > 0]
        if ratios:
            text += f" Our means are {_span(ratios)}× the paper's."
    return text


def _why(rows: Mapping[str, Mapping[str, Any]], paper: Mapping[str, Any],
         refs: Sequence[str], mismatch_N: Mapping[str, float] | None) -> list[str]:
    out = []
    explained = set()
    ours = {c: [_num((rows[c].get(r) or {}).get("rmse_mean_N")) for r in refs] for c in rows}
    # the standard MPC against the adaptive one: the paper's gap, and ours
    if all(c in ours and c in paper for c in ("nnmpc", "adaptive")):
        ratio_here = [s / a for s, a in zip(ours["nnmpc"], ours["adaptive"], strict=True)
                      if math.isfinite(s) and math.isfinite(a) and a > 0]
        ratio_paper = [_num(paper["nnmpc"].get(r)) / _num(paper["adaptive"].get(r)) for r in refs
                       if _num(paper["adaptive"].get(r)) > 0]
        if (ratio_here and ratio_paper and min(ratio_paper) > 1 + TIE_FRACTION
                and max(ratio_here) < min(ratio_paper)):
            line = (f"**The standard MPC is closer to the adaptive one here than in the paper** "
                    f"(its RMSE {_span(ratio_here)}× the adaptive one's on the references, in "
                    f"the paper {_span(ratio_paper, 1)}×): {MODEL_MATCHES_TWIN}")
            if mismatch_N and "nnmpc" in mismatch_N and "adaptive" in mismatch_N:
                line += (f". Under the model mismatch of Fig. 8 the difference appears: "
                         f"steady-state error `nnmpc` {_fmt(mismatch_N['nnmpc'])} N, `adaptive` "
                         f"{_fmt(mismatch_N['adaptive'])} N")
            out.append(line + ".")
    # the shipped adaptive against itself on the paper's cost
    pair = next(((m, p) for m, p in _MARGIN_PAIRS if m in ours and p in ours), None)
    if pair is not None:
        shipped, paper_cost = pair
        worse = [r for r, a, g in zip(refs, ours[shipped], ours[paper_cost], strict=True)
                 if math.isfinite(a) and math.isfinite(g) and a > g * (1 + TIE_FRACTION)]
        if worse:
            vals = "; ".join(f"{_fmt(ours[shipped][refs.index(r)])} N against "
                             f"{_fmt(ours[paper_cost][refs.index(r)])} N"
                             + (f" on the {r}" if len(worse) > 1 else "") for r in worse)
            out.append(f"**The shipped `adaptive` (`{shipped}`) is behind `{paper_cost}`** (the "
                       f"same update on the paper's cost) on {_refs(worse)} ({vals}): "
                       f"{MECHANISMS['adaptive-margin']}.")
            explained.add(shipped)
    # those far behind the best
    best = {r: min((v[i] for v in ours.values() if math.isfinite(v[i])), default=math.nan)
            for i, r in enumerate(refs)}
    for c, vals in ours.items():
        behind = [(r, v, v / best[r]) for r, v in zip(refs, vals, strict=True)
                  if math.isfinite(v) and best[r] > 0 and v > BEHIND_RATIO * best[r]]
        if not behind or c in explained:
            continue
        what = "; ".join(f"{r} {_fmt(v)} N, {ratio:.1f}× the best" for r, v, ratio in behind)
        late = [abs(_num(x)) for r, _v, _ in behind
                for x in ((rows[c].get(r) or {}).get("steady_state_error_N") or [])
                if math.isfinite(_num(x))]
        if late and max(late) > min(best[r] for r, _, _ in behind):
            # an offset larger than the best controller's whole error: it is off the reference
            what += f"; mean error over the last second up to {_fmt(max(late))} N"
        mech = MECHANISMS.get(c, "no mechanism is documented for it; its runs are in the "
                                 "results")
        out.append(f"**`{c}` falls behind** (more than {BEHIND_RATIO:g}× the best on "
                   f"{_refs([r for r, _, _ in behind])}: {what}): {mech}.")
    return out


def table4_story(rows: Mapping[str, Any], paper: Mapping[str, Any], *,
                 references: Sequence[str] = REFERENCES,
                 mismatch_N: Mapping[str, float] | None = None) -> list[str]:
    """The controllers' verdict in words: paragraphs of Markdown (``**bold**``, ```name```).

    Parameters
    ----------
    rows : mapping
        ``{controller: {reference: run}}`` (a Table IV of ``flexmpc demo`` or of the
        reproduction), each run with ``rmse_mean_N`` (N) and, where known, ``rmse_true_force_N``
        (inner, outer; N), ``overshoot_true_force_pct`` (inner, outer; %),
        ``line_width_deviation_um`` (inner, outer; µm) and ``steady_state_error_N`` (inner,
        outer; N, the mean error of the last second); a
        controller that did not run: ``{"status": ..., "reason": ...}``.
    paper : mapping
        The paper's Table IV, ``{controller: {reference: RMSE (N)}}``.
    references : sequence of str
    mismatch_N : mapping, optional
        Worst steady-state error per controller under the model mismatch of Fig. 8, N
        (``{"nnmpc": ..., "adaptive": ...}``), cited where it explains a difference.

    Returns
    -------
    list of str
        Who wins on which metric; the paper's values beside ours; why those that differ from
        the paper or fall behind the rest do.
    """
    refs = list(references)
    ran = _ran(rows)
    out = [_who_wins(ran, refs)]
    if not ran:
        return out
    ran = {c: r for c, r in ran.items() if any(
        math.isfinite(_num((r.get(ref) or {}).get("rmse_mean_N"))) for ref in refs)}
    out.append(_beside_paper(ran, paper, refs))
    out += _why(ran, paper, refs, mismatch_N)
    missing = [c for c, r in rows.items() if c not in ran]
    if missing:
        out.append(f"Did not run or has no finite RMSE: {_names(missing)} (see the results).")
    return out


def phenomena_story(verdicts: Mapping[str, Mapping[str, Any]]) -> str:
    """One paragraph over the reproduction's verdicts: how many of the paper's phenomena appear
    here, which, and what is missing where one does not.

    Parameters
    ----------
    verdicts : mapping
        ``{title: {"appears": bool | None, "missing"?: str}}`` (the sections' ``phenomenon``,
        :mod:`flexmpc.experiments.phenomena`), in report order.
    """
    yes = [t for t, v in verdicts.items() if v.get("appears") is True]
    no = [(t, v.get("missing", "")) for t, v in verdicts.items() if v.get("appears") is False]
    unknown = [t for t, v in verdicts.items() if v.get("appears") not in (True, False)]
    text = (f"**The paper's phenomena on this twin: {len(yes)} of {len(verdicts)} appear**"
            + (f" ({', '.join(yes)})" if yes else "") + ".")
    if no:
        text += " Not here: " + "; ".join(f"{t} ({m})" if m else t for t, m in no) + "."
    if unknown:
        text += f" Not judged (incomplete results): {', '.join(unknown)}."
    return text + " Each section below ends with its verdict; docs/reproduce.md gives the mechanisms."


def plain(text: str) -> str:
    """``text`` without its Markdown emphasis and code marks (for a terminal)."""
    return text.replace("**", "").replace("`", "")
