"""``flexmpc demo --quick``: the end-to-end job writes its figures, tables and report."""

from __future__ import annotations

import json
from pathlib import Path

from flexmpc._io import MARKER
from flexmpc.cli import main
from flexmpc.report.story import REFERENCES, plain
from tests.report.test_no_machine_paths import absolute_paths

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_quick_demo_end_to_end(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # --out as a user gives it: relative
    assert main(["demo", "--quick", "--out", "demo"]) == 0
    out = tmp_path / "demo"
    printed = capsys.readouterr()
    for name in ("pulse_train.png", "fig7_identification.png", "tracking.png"):
        data = (out / name).read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 20_000, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["identification"]["one_step_rmse_N"]["mean"] < 0.06
    table4 = summary["control"]["table4"]
    for ref in ("step", "ramp", "sine"):
        assert table4["adaptive"][ref]["rmse_mean_N"] < 0.075
        # the bias update against the full update on the same cost (4) (adaptive's own cost
        # also hedges one period of extra loop delay, which costs it step RMSE)
        assert (table4["adaptive-gd"][ref]["rmse_mean_N"]
                < table4["full-update"][ref]["rmse_mean_N"])
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 3
    assert "Table IV" in (out / "report.md").read_text()
    # no temporary files left behind, only the marker of a directory flexmpc made
    assert [p.name for p in out.glob(".*")] == [MARKER]
    # no folder of this machine in anything it wrote or printed
    texts = {p.name: p.read_text("utf-8") for p in out.iterdir()
             if p.suffix in (".md", ".html", ".json")}
    for name, text in {**texts, "stdout": printed.out, "stderr": printed.err}.items():
        assert not absolute_paths(text, tmp_path, Path.home()), name
    # the summary, the report and the printout open / end with the verdict, from the results
    verdict = summary["verdict"]
    assert next(iter(summary)) == "verdict" and len(verdict) >= 3
    md = (out / "report.md").read_text()
    assert md.split("\n## ")[1].startswith("Verdict") and all(p in md for p in verdict)
    assert printed.out.rstrip().endswith(plain(verdict[-1]))
    one_step = summary["identification"]["one_step_rmse_N"]["mean"]
    assert f"{one_step:.4f} N" in verdict[0]
    wins = next(p for p in verdict if p.startswith("**Who wins.**"))
    for ref in REFERENCES:
        rmse = {c: v[ref]["rmse_mean_N"] for c, v in table4.items()}
        best = min(rmse, key=rmse.get)
        assert f"{ref} `{best}` {rmse[best]:.4f} N" in wins
