"""Table IV's page and story report the true force's per-step overshoot and the line-width
deviation, and the seeds its cells average over, from the results alone."""

from __future__ import annotations

import json
from pathlib import Path

from flexmpc.report import story
from flexmpc.report.writer import build_blocks

RECORDED = Path(__file__).parent / "data" / "quick_results.json"


def _with_seeds_and_widths() -> dict:
    """The recorded reproduction, its Table IV cells given a spread over 3 seeds and a
    line-width deviation of 0.01 µm per 0.1 N of true-force RMSE (a stand-in, distinct per
    controller)."""
    results = json.loads(RECORDED.read_text("utf-8"))
    t4 = results["table4"]
    t4["n_seeds"] = 3
    for row in t4["rmse"].values():
        for cell in row.values():
            if isinstance(cell, dict) and cell.get("rmse_true_force_N"):
                cell["line_width_deviation_um"] = [0.1 * v for v in cell["rmse_true_force_N"]]
                cell["spread"] = {"rmse_mean_N": 0.0012}
    return results


def _table4_section(blocks: list) -> list:
    heads = [i for i, b in enumerate(blocks) if b[0] == "h2"]
    start = next(i for i in heads if blocks[i][1].startswith("Table IV"))
    end = next((i for i in heads if i > start), len(blocks))
    return blocks[start:end]


def test_the_section_shows_the_overshoot_the_line_width_and_the_seeds():
    results = _with_seeds_and_widths()
    section = _table4_section(build_blocks(results))
    text = " ".join(b[1] for b in section if b[0] == "p")
    assert "mean over 3 twin seeds" in text and "within 1 s of the step" in text
    main = next(b for b in section if b[0] == "table")
    adaptive = next(r for r in main[2] if "adaptive" in r[0] and "margin" not in r[0])
    assert "± 0.0012" in adaptive[1]
    said = next(i for i, b in enumerate(section)
                if b[0] == "p" and "line width the true contact force prints" in b[1])
    width = section[said + 1]
    assert width[0] == "table" and width[1] == ["controller", "step", "ramp", "sine"]
    # each cell is the controller's inner / outer deviation, to 1 nm
    cell = results["table4"]["rmse"]["pid"]["ramp"]["line_width_deviation_um"]
    pid = next(r for r in width[2] if "pid" in r[0].lower() and "ff" not in r[0].lower())
    assert pid[2] == f"{cell[0]:.3f} / {cell[1]:.3f}"


def test_without_a_line_width_the_section_has_no_width_table():
    results = json.loads(RECORDED.read_text("utf-8"))
    section = _table4_section(build_blocks(results))
    assert not any("line width the true contact force prints" in b[1]
                   for b in section if b[0] == "p")


def test_the_story_names_the_least_line_width_deviation():
    results = _with_seeds_and_widths()
    rows = results["table4"]["rmse"]
    text = story.table4_story(rows, results["table4"]["paper"]["rmse_N"])[0]
    assert "least line-width deviation" in text.lower()
    ran = {c: r for c, r in rows.items() if not r.get("status")}
    step = {c: sum(r["step"]["line_width_deviation_um"]) / 2 for c, r in ran.items()
            if r.get("step", {}).get("line_width_deviation_um")}
    best = min(step, key=step.get)
    assert f"step `{best}` {step[best]:.3f} µm" in text
