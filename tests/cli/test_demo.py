"""``flexmpc demo --quick``: the end-to-end job writes its figures, tables and report."""

from __future__ import annotations

import json

from flexmpc._io import MARKER
from flexmpc.cli import main

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_quick_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--out", str(out)]) == 0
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
