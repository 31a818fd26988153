"""Each experiment's ``run`` on a tiny configuration, and the orchestrator's result keys."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexmpc.control import registry
from flexmpc.errors import InputError
from flexmpc.experiments import (
    fig8,
    fig12,
    fig13,
    monte_carlo,
    table1,
    table2,
    table3,
    table4,
    table5,
    table6_7,
)
from flexmpc.experiments.config import ReproduceConfig, full_config, quick_config
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.reproduce import RESULT_KEYS, run_reproduction


def _json(result):
    return json.loads(json.dumps(result, allow_nan=False))


def test_paper_values_carry_the_citation_and_the_tables():
    pv = paper_values()
    assert pv["citation"]["doi"] == "10.1109/TMECH.2022.3172949"
    assert pv["table4"]["rmse_N"]["adaptive"]["ramp"] == 0.0647
    assert pv["table6"]["rows_from_P_equals_M_ms"]["2"][5] == 4.22  # M = 2, P = 7
    assert pv["table2"]["rows_from_P_equals_M_rmse_N"]["1"][0] is None  # M = P = 1 unstable
    assert len(pv["table6"]["rows_from_P_equals_M_ms"]["10"]) == 11


def test_config_validation_names_the_argument():
    with pytest.raises(InputError, match="grid_M"):
        quick_config(grid_M=(2, 1))
    with pytest.raises(InputError, match="ident_samples"):
        quick_config(ident_samples=10)
    with pytest.raises(InputError, match="speed_sweep_mm_per_s"):
        quick_config(speed_sweep_mm_per_s=(0.0,))
    for bad in (0, 2.5, True):
        with pytest.raises(InputError, match="table4_seeds"):
            quick_config(table4_seeds=bad)
    full = full_config()
    assert full.table4_seeds == 5 and quick_config().table4_seeds == 3
    assert len(full.grid_cells) == 155 and len(full.timing_cells) == 155
    assert abs(full.fig12_duration_s - 169.646) < 1e-2
    assert isinstance(quick_config(), ReproduceConfig)


def test_table1_has_the_nn_row_and_fig7(tiny, context):
    r = _json(table1.run(tiny, context))
    nn = r["rows"][0]
    assert nn["model"] == "nn" and 0 < nn["rmse_N"] < 0.2
    assert len(r["rows"]) == 1 + len(tiny.table1_models)
    assert len(r["fig7"]["time_s"]) == len(r["fig7"]["y_N"]) > 100
    assert r["paper"]["rows"][-1]["rmse_N"] == 0.048


def test_table2_grid_and_criterion(tiny, context):
    r = _json(table2.run(tiny, context))
    assert [(c["M"], c["P"]) for c in r["cells"]] == [(1, 2), (1, 7), (2, 2), (2, 7)]
    assert all(c["stable"] for c in r["cells"]), [c["reasons"] for c in r["cells"]]
    assert all(0 < c["mean_rmse_N"] < 1.0 for c in r["cells"])
    assert r["cells"][3]["paper_mean_rmse_N"] == 0.85
    assert "unstable" in r["criterion"]


def test_instability_criterion_flags_each_part():
    ok = {"finite": True, "faults": [], "late_rms_error_N": [0.1, 0.1],
          "steady_state_error_N": [0.0, 0.0], "late_input_travel_V": [0.5, 0.5],
          "saturated_fraction": 0.0}
    assert table2.instability_reasons(ok) == []
    assert table2.instability_reasons({**ok, "finite": False})
    assert table2.instability_reasons({**ok, "faults": ["stroke_limit"]})
    assert table2.instability_reasons({**ok, "late_rms_error_N": [0.1, 0.9]})
    # a constant offset is a steady-state error, not instability
    offset = {**ok, "late_rms_error_N": [0.7, 0.1], "steady_state_error_N": [0.7, 0.0]}
    assert table2.instability_reasons(offset) == []
    lost = {**ok, "late_rms_error_N": [9.0, 0.1], "steady_state_error_N": [-9.0, 0.0]}
    assert any("lost" in r for r in table2.instability_reasons(lost))
    assert table2.instability_reasons({**ok, "late_input_travel_V": [9.0, 0.1]})
    assert table2.instability_reasons({**ok, "saturated_fraction": 0.9})


def test_table3_a_larger_move_weight_slows_the_rise(tiny, context):
    """Table III's trade-off with lambda, measured on the twin: the rise time (10-90 %) grows with
    the move weight at both ends, every step is reached, and no weight overshoots by more than
    5 % (the overshoot itself is not monotone in lambda, here as in the paper's 0.32 / 0.26 /
    0.32 %)."""
    r = _json(table3.run(tiny, context))
    rows = sorted(r["rows"], key=lambda row: row["lambda"])
    assert [row["lambda"] for row in rows] == [0.01, 0.1, 1.0]
    for end in (0, 1):
        rise = [row["rise_time_ms_per_end"][end] for row in rows]
        over = [row["overshoot_pct_per_end"][end] for row in rows]
        assert None not in rise, rise
        assert rise[0] < rise[1] < rise[2], f"end {end}: rise times {rise} ms"
        assert max(over) < 5.0, f"end {end}: overshoots {over} %"
    # lambda = 1 is markedly slower: the move penalty dominates the tracking error
    assert rows[2]["rise_time_ms"] > 2 * rows[0]["rise_time_ms"]


def test_fig8_bias_update_removes_the_mismatch_offset(tiny, context):
    r = _json(fig8.run(tiny, context))
    none = np.abs(r["laws"]["none"]["steady_state_error_N"]).max()
    bias = np.abs(r["laws"]["biases_only"]["steady_state_error_N"]).max()
    assert none > 0.2 and bias < 0.05


def test_table4_rows_and_traces(tiny, context):
    r = _json(table4.run(tiny, context))
    # the paper's adaptive (its cost) and, beside it, the shipped default with its margin
    assert set(r["rmse"]) == {*tiny.table4_controllers, table4.MARGIN_ROW}
    assert r["margin_row"] == table4.MARGIN_ROW
    for ctrl in r["rmse"]:
        for ref in ("step", "ramp", "sine"):
            cell = r["rmse"][ctrl][ref]
            assert 0 < cell["rmse_mean_N"] < 1.5
            # a cell over the seeds, the same for every row: the mean of its runs, their spread
            assert cell["seeds"] == table4.seeds(tiny, ref) and cell["n_seeds"] == 2
            assert len(set(cell["seeds"])) == 2
            per = cell["per_seed"]["rmse_mean_N"]
            assert cell["rmse_mean_N"] == pytest.approx(np.mean(per))
            assert cell["spread"]["rmse_mean_N"] == pytest.approx(np.std(per, ddof=1))
            assert len(cell["per_seed"]["line_width_deviation_um"]) == 2
            assert all(0 <= w < 1.0 for w in cell["line_width_deviation_um"])
        assert r["rmse"][ctrl]["step"]["overshoot_true_force_pct"][0] >= 0
        assert r["rmse"][ctrl]["sine"]["overshoot_true_force_pct"] == [None, None]
    assert r["n_seeds"] == 2 and "mean over 2 twin seeds" in r["caption"]
    assert set(r["traces"]) >= {"adaptive", "nnmpc"}
    rows = table4.rows(tiny)
    assert rows["adaptive"] == ("adaptive", registry.paper_cost_overrides("adaptive"))
    assert rows[table4.MARGIN_ROW] == ("adaptive", None)
    # the two adaptive rows differ: the margin's move weight smooths the step
    assert (r["rmse"]["adaptive"]["step"]["rmse_mean_N"]
            != r["rmse"][table4.MARGIN_ROW]["step"]["rmse_mean_N"])


def test_fig12_fig13_share_runs(tiny, context):
    a = _json(fig12.run(tiny, context))
    b = _json(fig13.run(tiny, context))
    assert a["runs"]["adaptive"]["rmse_N"][0] < 0.2
    m = b["maps"]["adaptive"]
    assert 0.03 < m["inner_mean_MPa"] < 0.2 and m["abs_difference_MPa"] >= 0
    assert len(m["map"]["pressure_MPa"][0]) == 8
    assert b["paper"]["inner_outer_difference_MPa"]["nnmpc"] == 0.0883


def test_table5_line_width_model(tiny, context):
    r = _json(table5.run(tiny, context))
    assert r["model"]["sensitivity_um_per_MPa"] == pytest.approx(0.29 / 0.0082, rel=1e-9)
    assert r["nominal"]["force_N"] == pytest.approx([15.0, 15.0], abs=1e-4)
    row = r["rows"]["adaptive"]
    assert 40 < row["inner"]["mean_um"] < 50 and row["inner"]["std_um"] >= 0.5


def test_table6_7_timing(tiny, context):
    r6 = _json(table6_7.run(tiny, context))
    assert [(c["M"], c["P"]) for c in r6["cells"]] == [(2, 2), (2, 7)]
    assert all(c["median_ms"] > 0 for c in r6["cells"])
    r7 = _json(table6_7.run_table7(tiny, context))
    assert sum(r7["percent"].values()) == pytest.approx(100.0)
    assert r7["paper"]["percent"]["gradient"] == 96.0


def test_monte_carlo(tiny, context):
    r = _json(monte_carlo.run(tiny, context))
    assert len(r["draws"]) == 2
    assert r["controllers"]["adaptive"]["n"] == 2
    assert r["speed_sweep"]["runs"][0]["web_speed_mm_per_s"] == 1.0
    v = monte_carlo.draw_variant(5)
    assert 8 <= v["flexure_stiffness_N_per_mm"] <= 12 and 1 <= v["web_speed_mm_per_s"] <= 10
    assert v == monte_carlo.draw_variant(5)


def test_run_reproduction_has_every_key(tiny, context):
    cfg = tiny.__class__(**{**tiny.__dict__, "grid_M": (2,), "grid_P": (7,), "mc_draws": 1})
    r = _json(run_reproduction(cfg, workers=1, context=context))
    assert list(r)[: len(RESULT_KEYS)] == list(RESULT_KEYS)
    assert r["meta"]["runner"]["mode"] == "serial"
    assert r["meta"]["failed_tasks"] == {}
