"""The story the demo's and the reproduction's pages open with: every word chosen by the results.

``data/quick_results.json`` is a recorded reproduction (``flexmpc reproduce --quick --plant fast
--lags 2``, seed 0; traces and pressure maps dropped, floats to 6 digits).  The expectations are
computed here from the data the story is given, never written in.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc._paper import paper_values
from flexmpc.report import story
from flexmpc.report.writer import VERDICT_TITLES, build_blocks
from tests.conftest import examples

RECORDED = Path(__file__).parent / "data" / "quick_results.json"
REFS = story.REFERENCES
CONTROLLERS = ("pid", "pid-ff", "nnmpc", "robust", "adaptive", "adaptive-margin", "adaptive-gd",
               "adaptive-paper", "full-update")


def _recorded() -> dict:
    return json.loads(RECORDED.read_text("utf-8"))


def _rmse(rows: dict, c: str, ref: str) -> float:
    return rows[c][ref]["rmse_mean_N"]


def _best(rows: dict, ref: str) -> tuple[str, float]:
    vals = {c: _rmse(rows, c, ref) for c, r in rows.items() if not r.get("status")}
    best = min(vals, key=vals.get)
    return best, vals[best]


def _behind(rows: dict) -> set[str]:
    """Controllers above BEHIND_RATIO times the best on some reference."""
    out = set()
    for ref in REFS:
        _, best = _best(rows, ref)
        out |= {c for c in rows if _rmse(rows, c, ref) > story.BEHIND_RATIO * best}
    return out


def _check(rows: dict, paper: dict, text: list[str]) -> None:
    """What the story must say about ``rows``, worked out from them."""
    wins, beside, *why = text
    assert wins.startswith("**Who wins.**")
    for ref in REFS:  # the winner of each reference, with its value
        c, v = _best(rows, ref)
        assert f"{ref} `{c}` {v:.4f} N" in wins
    assert beside.startswith("**Beside the paper**")
    for c in paper:  # the paper's values beside ours
        if c in rows:
            assert (" / ".join(f"{_rmse(rows, c, r):.4f}" for r in REFS) + " N, paper "
                    + " / ".join(f"{paper[c][r]:.4f}" for r in REFS)) in beside
    paper_best = {r: min(paper, key=lambda c, r=r: paper[c][r]) for r in REFS}
    for c in set(paper_best.values()):
        refs = [r for r in REFS if paper_best[r] == c]
        words = "all three references" if len(refs) == 3 else "the " + " and ".join(refs)
        assert "The paper's best: " in beside and f"`{c}` on {words}" in beside
    behind = _behind(rows)
    explained = {c for c in rows if any(p.startswith(f"**`{c}` falls behind**") for p in why)}
    # the shipped adaptive (its delay margin) against the same update on the paper's cost
    pair = next(((m, q) for m, q in story._MARGIN_PAIRS if m in rows and q in rows), None)
    margin_line = any(p.startswith("**The shipped `adaptive`") for p in why)
    assert margin_line == (pair is not None and any(
        _rmse(rows, pair[0], r) > (1 + story.TIE_FRACTION) * _rmse(rows, pair[1], r)
        for r in REFS))
    here = [_rmse(rows, "nnmpc", r) / _rmse(rows, "adaptive", r) for r in REFS]
    there = [paper["nnmpc"][r] / paper["adaptive"][r] for r in REFS]
    assert (story.MODEL_MATCHES_TWIN in " ".join(why)) == (
        min(there) > 1 + story.TIE_FRACTION and max(here) < min(there))
    assert explained == behind - ({pair[0]} if margin_line else set())
    for c in rows:  # a mechanism is said exactly where its controller falls behind
        mech = story.MECHANISMS.get(c)
        if mech and not (margin_line and c == pair[0]):
            shared = [o for o, m in story.MECHANISMS.items() if m == mech and o != c]
            if not any(o in behind for o in shared):
                assert (mech in " ".join(why)) == (c in behind), c


def test_the_recorded_reproduction_s_story_follows_its_results():
    results = _recorded()
    t4 = results["table4"]
    text = story.table4_story(t4["rmse"], t4["paper"]["rmse_N"])
    _check(t4["rmse"], t4["paper"]["rmse_N"], text)


def test_the_report_opens_with_the_verdict():
    results = _recorded()
    blocks = build_blocks(results)
    assert blocks[0][0] == "h1"
    heads = [b for b in blocks if b[0] == "h2"]
    assert heads[0] == ("h2", "Verdict")
    first = blocks.index(heads[0])
    opening = [b[1] for b in blocks[first + 1: blocks.index(heads[1])]]
    # the phenomena counted from the sections' verdicts
    verdicts = [results[k]["phenomenon"] for k in VERDICT_TITLES]
    n_yes = sum(v["appears"] is True for v in verdicts)
    assert opening[0].startswith(f"**The paper's phenomena on this twin: {n_yes} of "
                                 f"{len(verdicts)} appear**")
    for key, title in VERDICT_TITLES.items():
        v = results[key]["phenomenon"]
        if v["appears"] is False and v.get("missing"):
            assert f"{title} ({v['missing']})" in opening[0]
    t4 = results["table4"]
    assert opening[1:] == story.table4_story(t4["rmse"], t4["paper"]["rmse_N"],
                                             mismatch_N=_fig8_offsets(results))


def _fig8_offsets(results: dict) -> dict:
    return {v["controller"]: max(abs(x) for x in v["steady_state_error_N"])
            for v in results["fig8"]["laws"].values() if v.get("steady_state_error_N")}


def test_the_standard_mpc_closer_to_the_adaptive_one_is_explained_with_the_mismatch():
    results = _recorded()
    t4 = results["table4"]
    rows, paper = t4["rmse"], t4["paper"]["rmse_N"]
    # the paper's standard MPC is well behind its adaptive one: explained when ours ties
    for ref in REFS:
        rows["nnmpc"][ref]["rmse_mean_N"] = rows["adaptive"][ref]["rmse_mean_N"]
    offsets = _fig8_offsets(results)
    text = " ".join(story.table4_story(rows, paper, mismatch_N=offsets))
    assert story.MODEL_MATCHES_TWIN in text
    assert f"`nnmpc` {offsets['nnmpc']:.4f} N, `adaptive` {offsets['adaptive']:.4f} N" in text
    # and not said when the standard MPC is as far behind here as in the paper
    gap = min(paper["nnmpc"][r] / paper["adaptive"][r] for r in REFS)
    for ref in REFS:
        rows["nnmpc"][ref]["rmse_mean_N"] = gap * rows["adaptive"][ref]["rmse_mean_N"]
    assert story.MODEL_MATCHES_TWIN not in " ".join(story.table4_story(rows, paper))
    rows["nnmpc"]["ramp"]["rmse_mean_N"] *= 0.9  # closer on the ramp only: the gap is still
    assert story.MODEL_MATCHES_TWIN not in " ".join(story.table4_story(rows, paper))


def test_a_controller_that_loses_the_reference_is_named_with_its_mechanism():
    rows = _recorded()["table4"]["rmse"]
    paper = paper_values()["table4"]["rmse_N"]
    for ref, scale in zip(REFS, (120.0, 300.0, 90.0), strict=True):
        rows["full-update"][ref]["rmse_mean_N"] = scale * rows["adaptive"][ref]["rmse_mean_N"]
        rows["full-update"][ref]["steady_state_error_N"] = [scale / 20, -scale / 30]
    text = story.table4_story(rows, paper)
    line = next(p for p in text if p.startswith("**`full-update` falls behind**"))
    assert story.MECHANISMS["full-update"] in line
    assert "on all three references" in line
    worst = max(scale / 20 for scale in (120.0, 300.0, 90.0))
    assert f"up to {worst:.4f} N" in line
    _check(rows, paper, text)


def test_a_controller_that_did_not_run_is_said_so():
    rows = _recorded()["table4"]["rmse"]
    rows["robust"] = {"status": "error", "reason": "boom"}
    text = story.table4_story(rows, paper_values()["table4"]["rmse_N"])
    assert text[-1].startswith("Did not run") and "`robust`" in text[-1]


_rmse_values = st.floats(min_value=0.01, max_value=20.0, allow_nan=False)


@settings(max_examples=examples(60), deadline=None)
@given(st.lists(st.lists(_rmse_values, min_size=3, max_size=3), min_size=len(CONTROLLERS),
                max_size=len(CONTROLLERS)))
def test_any_table_s_story_names_its_winners_and_those_behind(values):
    rows = {c: {r: {"rmse_mean_N": v, "rmse_N": [v, v]} for r, v in zip(REFS, vals, strict=True)}
            for c, vals in zip(CONTROLLERS, values, strict=True)}
    paper = paper_values()["table4"]["rmse_N"]
    text = story.table4_story(rows, paper)
    _check(rows, paper, text)
    # the numbers said are the data's (RMSEs to 4 digits) or ratios of them
    said = set(re.findall(r"\d+\.\d+", " ".join(text)))
    data = {f"{v:.4f}" for vals in values for v in vals} | {
        f"{x:.4f}" for c in paper.values() for x in c.values()}
    ratios = {f"{a / b:.{d}f}" for vals in values for a in vals
              for other in values for b in other for d in (1, 2)}
    ratios |= {f"{a / b:.{d}f}" for c in paper.values() for a in c.values()
               for o in paper.values() for b in o.values() for d in (1, 2)}
    means = [sum(v) / 3 for v in values[:]] + [sum(c.values()) / 3 for c in paper.values()]
    ratios |= {f"{a / b:.2f}" for a in means for b in means}
    assert said <= data | ratios


def test_phenomena_story_counts_what_appears():
    v = {"Table I": {"appears": True}, "Table II": {"appears": False, "missing": "no cell"},
         "Fig. 8": {"appears": None}}
    text = story.phenomena_story(v)
    assert "1 of 3 appear** (Table I)" in text
    assert "Table II (no cell)" in text and "Not judged (incomplete results): Fig. 8" in text


@pytest.mark.parametrize("text", ["**a** `b`", "plain"])
def test_plain_drops_the_marks(text):
    assert "*" not in story.plain(text) and "`" not in story.plain(text)
