"""The Table IV comparison and its figure."""

from __future__ import annotations

import numpy as np

from flexmpc.report.tracking import plot_tracking
from flexmpc.sim.compare import compare_controllers, format_table4


def test_compare_writes_table4_entries_and_a_figure(tmp_path):
    comp = compare_controllers(None, controllers=("pid",), references=("ramp",))
    entry = comp.table4["pid"]["ramp"]
    assert len(entry["rmse_N"]) == 2
    assert entry["rmse_mean_N"] == np.mean(entry["rmse_N"])
    assert 0.0 < entry["rmse_mean_N"] < 0.2
    assert "| pid |" in format_table4(comp.table4)
    png = plot_tracking(comp.results, tmp_path / "f.png", controllers=("pid",))
    assert png.stat().st_size > 1000
