"""A comparison's cell over twin seeds (flexmpc.sim.seed_cells): the mean, spread and
every seed's value of each figure, and nothing of a run lost."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.sim.seed_cells import per_seed_values, seed_cell
from tests.conftest import examples


def _run(rmse, pair, *, status=None, faults=(), diverged=None):
    out = {"rmse_mean_N": rmse, "rmse_N": pair, "finite": diverged is None,
           "status_counts": status or {"ok": 10}, "faults": list(faults),
           "solve_time_us": {"median": 100.0 * rmse, "max": 1000.0 * rmse}, "controller": "pid"}
    if diverged:
        out["diverged"] = diverged
    return out


@settings(max_examples=examples(40), deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 10.0), st.floats(0.0, 10.0)), min_size=1, max_size=6))
def test_each_figure_is_the_mean_over_the_seeds_with_its_spread_and_values(values):
    runs = [_run(a, [a, b]) for a, b in values]
    cell = seed_cell(runs, list(range(len(runs))))
    a = np.array([v[0] for v in values])
    b = np.array([v[1] for v in values])
    assert cell["rmse_mean_N"] == pytest.approx(np.mean(a))
    assert cell["rmse_N"] == pytest.approx([np.mean(a), np.mean(b)])
    assert cell["per_seed"]["rmse_mean_N"] == list(a)
    assert cell["per_seed"]["rmse_N"] == [[x, y] for x, y in values]
    if len(values) > 1:
        assert cell["spread"]["rmse_mean_N"] == pytest.approx(np.std(a, ddof=1))
        assert cell["spread"]["rmse_N"][1] == pytest.approx(np.std(b, ddof=1))
    else:
        assert cell["spread"]["rmse_mean_N"] is None
    assert cell["solve_time_us"]["max"] == pytest.approx(1000.0 * np.mean(a))
    assert cell["status_counts"] == {"ok": 10 * len(values)}
    assert cell["n_seeds"] == len(values) and cell["controller"] == "pid"
    assert per_seed_values(cell, "rmse_N") == pytest.approx(list((a + b) / 2))


def test_a_diverged_seed_leaves_the_mean_undefined_and_is_kept():
    runs = [_run(0.03, [0.03, 0.03], faults=["stroke_limit"]),
            {"rmse_mean_N": None, "rmse_N": [None, None], "finite": False, "faults": [],
             "diverged": "FloatingPointError: overflow"},
            _run(0.05, [0.05, 0.04], status={"ok": 8, "saturated": 2})]
    cell = seed_cell(runs, [7, 8, 9])
    assert cell["rmse_mean_N"] is None and cell["rmse_N"] == [None, None]
    assert cell["per_seed"]["rmse_mean_N"] == [0.03, None, 0.05]
    assert cell["finite"] is False
    assert cell["diverged"] == ["seed 1: FloatingPointError: overflow"]
    assert cell["faults"] == ["stroke_limit"]
    assert cell["status_counts"] == {"ok": 18, "saturated": 2}
    assert per_seed_values(cell, "rmse_mean_N") == [0.03, None, 0.05]


def test_a_run_without_seeds_gives_its_one_value_and_a_mismatch_is_refused():
    assert per_seed_values({"rmse_N": [0.02, 0.04]}, "rmse_N") == [pytest.approx(0.03)]
    assert per_seed_values({}, "rmse_N") == [None]
    with pytest.raises(ValueError, match="one run per seed"):
        seed_cell([_run(0.1, [0.1, 0.1])], [1, 2])
