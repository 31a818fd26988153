"""The report writer on synthetic results: self-contained HTML, every section, robust to gaps."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from flexmpc.cli import COMMAND_MODULES, main
from flexmpc.errors import InputError
from flexmpc.experiments.paper import paper_values
from flexmpc.report.writer import REQUIRED_KEYS, load_results, write_report

SECTION_TITLES = ("Table I and Fig. 7", "Table II", "Table III", "Fig. 8", "Table IV",
                  "Fig. 12", "Fig. 13", "Table V", "Tables VI and VII", "Monte Carlo")


def _trace(n: int, level: float = 12.0) -> dict:
    t = np.arange(n) * 0.02
    y = level + 0.05 * np.sin(np.column_stack([t, t + 1.0]))
    return {"time_s": t.tolist(), "y_N": y.tolist(), "reference_N": np.full((n, 2), level).tolist(),
            "u_V": np.full((n, 2), 1.0).tolist(), "true_force_N": y.tolist()}


def _run(rmse: float, trace: bool = True) -> dict:
    out = {"finite": True, "rmse_N": [rmse, rmse * 1.1], "rmse_mean_N": rmse * 1.05,
           "steady_state_error_N": [0.001, -0.002], "rmse_true_force_N": [rmse * 2, rmse * 2],
           "faults": []}
    if trace:
        out["trace"] = _trace(50)
    return out


def synthetic_results() -> dict:
    """A small results dict of the shape ``run_reproduction`` writes, with made-up numbers."""
    pv = paper_values()
    cells = [{"M": m, "P": p, "mean_rmse_N": 0.05 + 0.01 * m, "stable": not (m == 1 and p == 1),
              "reasons": [], "errors": []} for m in (1, 2) for p in (1, 7) if m <= p]
    strips = (np.arange(8) * 11.1 + 61.0).tolist()
    pmap = {"time_s": (np.arange(30) * 0.1).tolist(),
            "pressure_MPa": (0.06 + 0.01 * np.random.default_rng(0).random((30, 8))).tolist(),
            "strip_positions_mm": strips, "contact_width_mm": 88.9, "web_speed_mm_per_s": 1.0}
    portion = {"inner_mean_MPa": 0.061, "outer_mean_MPa": 0.066, "abs_difference_MPa": 0.005,
               "difference_MPa": 0.005, "inner_std_MPa": 0.001, "outer_std_MPa": 0.001}
    width = {"mean_um": 45.1, "std_um": 0.52}
    return {
        "table1": {"rows": [{"model": "nn", "label": "NN", "rmse_N": 0.04, "fit_time_s": 1.0,
                             "predict_time_s": 0.001, "multi_step_rmse_N": 0.07,
                             "free_run_rmse_N": 0.1},
                            {"model": "gp", "status": "unavailable", "reason": "not offered"}],
                   "n_samples": 5000, "identification": {}, "paper": pv["table1"],
                   "paper_labels": {"nn": "NN", "gp": "GP"},
                   "fig7": {"time_s": [0.0, 0.01, 0.02], "y_N": [[12, 12]] * 3,
                            "prediction_N": [[12, 12.01]] * 3, "error_N": [[0, -0.01]] * 3,
                            "rmse_N": [0.0, 0.01]}},
        "table2": {"controller": "adaptive", "M": [1, 2], "P": [1, 7], "cells": cells,
                   "criterion": "a stated criterion", "n_unstable": 1,
                   "best": {"M": 2, "P": 7, "mean_rmse_N": 0.07},
                   "paper_choice": {"M": 2, "P": 7, "mean_rmse_N": 0.07}, "paper": pv["table2"]},
        "table3": {"status": "unavailable", "reason": "controller 'adaptive' is not registered",
                   "paper": pv["table3"]},
        "fig8": {"plant": {"flexure_stiffness_N_per_mm": 12.0}, "level_N": 12.0,
                 "laws": {"none": {"controller": "nnmpc", **_run(0.7)},
                          "biases_only": {"controller": "adaptive", **_run(0.01)},
                          "weights_and_biases": {"controller": "full-update",
                                                 "status": "unavailable", "reason": "x"}},
                 "paper": pv["fig8"]},
        "table4": {"rmse": {"adaptive": {r: _run(0.03, False) for r in ("step", "ramp", "sine")},
                            "robust": {"status": "error", "reason": "boom"}},
                   "traces": {"adaptive": {r: _trace(40) for r in ("step", "ramp", "sine")}},
                   "paper": pv["table4"]},
        "fig12": {"level_N": 12.0, "duration_s": 3.0, "one_revolution_s": 169.6, "skip_s": 1.0,
                  "bound_N": 0.075, "runs": {"adaptive": {**_run(0.03), "within_bound": True}},
                  "paper": pv["fig12"]},
        "fig13": {"film_range_MPa": [0.05, 0.2], "skip_s": 1.0,
                  "maps": {"adaptive": {**portion, "map": pmap},
                           "nnmpc": {**portion, "map": pmap}}, "paper": pv["fig13"]},
        "table5": {"rows": {"adaptive": {"inner": width, "outer": width, "difference_um": 0.0}},
                   "model": {"w0_um": 45.0, "sensitivity_um_per_MPa": 35.4, "sigma0_um": 0.5,
                             "derivation": "S = 0.29 / 0.0082"},
                   "nominal": {"p0_MPa": 0.064}, "paper": pv["table5"]},
        "table6": {"controller": "adaptive", "iterations": 100, "M": [2], "P": [7],
                   "steps_per_cell": 20, "cells": [{"M": 2, "P": 7, "median_ms": 0.2,
                                                    "paper_ms": 4.22}],
                   "paper_over_ours_median": 21.1, "paper": pv["table6"]},
        "table7": {"status": "error", "reason": "timing failed", "paper": pv["table7"]},
        "monte_carlo": {"ranges": {"runout_um": {"low": 0.0, "high": 20.0}}, "level_N": 12.0,
                        "duration_s": 2.0, "bound_N": 0.075,
                        "controllers": {"adaptive": {"n": 2, "median_N": 0.03, "p90_N": 0.04,
                                                     "max_N": 0.04, "share_within_bound": 1.0,
                                                     "worse_end_rmse_N": [0.03, 0.04]}},
                        "draws": [{}, {}],
                        "speed_sweep": {"controller": "adaptive", "duration_s": 2.0,
                                        "runs": [{"web_speed_mm_per_s": 1.0, "rmse_N": [0.03, 0.03],
                                                  "within_bound": True}],
                                        "highest_speed_within_bound_mm_per_s": 1.0}},
        "meta": {"config": {"name": "synthetic"}, "runner": {"mode": "serial", "workers": 1},
                 "times_s": {"total_s": 1.0}, "failed_tasks": {"table7": "Error: timing failed"},
                 "citation": pv["citation"]},
    }


def test_report_is_self_contained_and_has_every_section(tmp_path):
    paths = write_report(synthetic_results(), tmp_path)
    html = (tmp_path / "report.html").read_text("utf-8")
    md = (tmp_path / "report.md").read_text("utf-8")
    # self-contained: no external resource of any kind, every image inline
    assert not re.search(r"""(src|href)=["'](?!data:)""", html)
    assert "http://" not in html and "https://" not in html.replace("https://doi.org", "")
    n_img = html.count("<img ")
    assert n_img == html.count('src="data:image/png;base64,') and n_img >= 8
    for title in SECTION_TITLES:
        assert title in html and title in md, title
    # tables beside the paper's values
    assert "0.0647" in md and "4.22" in md and "45.02" in md and "0.0883" in md
    assert "unavailable" in md and "failed" in md
    for name, p in paths.items():
        assert p.exists() and p.stat().st_size > 0, name
    assert {"table2_heatmap.png", "fig13_pressure_film.png", "monte_carlo.png"} <= set(paths)


def test_report_survives_a_section_of_the_wrong_shape(tmp_path):
    res = synthetic_results()
    res["fig12"] = {"runs": "not a dict"}
    write_report(res, tmp_path)
    assert "incomplete" in (tmp_path / "report.md").read_text("utf-8")


def test_load_results_refuses_missing_sections(tmp_path):
    path = tmp_path / "results.json"
    path.write_text(json.dumps({k: {} for k in REQUIRED_KEYS if k != "table5"}))
    with pytest.raises(InputError, match="table5"):
        load_results(path)
    with pytest.raises(InputError, match="does not exist"):
        load_results(tmp_path / "nope.json")


def test_cli_reproduce_from_results_writes_only_the_report(tmp_path, capsys):
    assert "reproduce" in COMMAND_MODULES
    src = tmp_path / "results.json"
    src.write_text(json.dumps(synthetic_results()))
    out = tmp_path / "out"
    assert main(["reproduce", "--from-results", str(src), "--out", str(out)]) == 0
    assert (out / "report.html").exists() and not (out / "results.json").exists()
    assert main(["reproduce", "--from-results", str(tmp_path / "x.json"), "--out", str(out)]) == 2
    assert main(["reproduce", "--workers", "0", "--out", str(out)]) == 2
    assert "--workers" in capsys.readouterr().err
