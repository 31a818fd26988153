"""The verdicts "the paper's phenomenon appears / does not appear here", on hand-made results."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.experiments.phenomena import PHENOMENA, THRESHOLDS, judge_all
from flexmpc.sim.seed_cells import seed_cell
from tests.conftest import examples
from tests.experiments.test_report import synthetic_results


def _table4(adaptive: float, pid: float, *, n_seeds: int = 5, noise: float = 0.0004,
            seed: int = 0) -> dict:
    """Table IV's cells over ``n_seeds`` seeds: each controller's RMSE plus the seed's share
    (common to every controller, as a seed's noise and runout are) and its own noise."""
    rng = np.random.default_rng(seed)
    common = 0.002 * rng.standard_normal(n_seeds)
    means = {"adaptive": adaptive, "pid": pid, "nnmpc": 0.2, "robust": 0.3}
    seeds = list(range(n_seeds))

    def cell(v):
        runs = [{"rmse_mean_N": float(v + common[i] + noise * rng.standard_normal())}
                for i in seeds]
        return seed_cell(runs, seeds)

    return {"rmse": {c: {r: cell(v) for r in ("step", "ramp", "sine")}
                     for c, v in means.items()}}


def test_every_section_gets_a_verdict_and_a_failed_one_is_not_judged():
    res = synthetic_results()
    out = judge_all(res)
    assert set(out) == set(PHENOMENA)
    assert out["table3"]["appears"] is None  # the synthetic table3 is unavailable
    assert out["table7"]["appears"] is None
    for v in out.values():
        assert v["paper"] and isinstance(v["evidence"], str)


@pytest.mark.parametrize("adaptive, pid, appears, missing", [
    (0.030, 0.050, True, ""),
    (0.050, 0.030, False, "worse than pid"),
    (0.040, 0.040, False, "not distinguishable from pid"),
    # 0.1 mN lower on average, where the seeds' own noise is 0.4 mN: no verdict of "better"
    (0.0330, 0.0331, False, "not distinguishable from pid"),
])
def test_table4_appears_only_when_adaptive_is_better_than_every_baseline_over_the_seeds(
        adaptive, pid, appears, missing):
    res = synthetic_results()
    res["table4"] = _table4(adaptive, pid)
    v = judge_all(res)["table4"]
    assert v["appears"] is appears
    assert "over 5 paired twin seeds" in v["evidence"]
    assert missing in v.get("missing", "")


def test_table4_on_one_seed_cannot_find_a_difference():
    res = synthetic_results()
    res["table4"] = _table4(0.030, 0.050, n_seeds=1)
    v = judge_all(res)["table4"]
    assert v["appears"] is False and "not distinguishable from pid" in v["missing"]


def test_table4_with_a_seed_that_diverged_is_not_a_win():
    res = synthetic_results()
    res["table4"] = _table4(0.030, 0.050)
    res["table4"]["rmse"]["adaptive"]["ramp"]["per_seed"]["rmse_mean_N"][2] = None
    v = judge_all(res)["table4"]
    assert v["appears"] is False and "ramp" in v["missing"]


def _table3(rise_ms, overshoot_pct):
    return {"rows": [{"lambda": lam, "rise_time_ms": r, "overshoot_pct": o,
                      "paper_rise_time_ms": p}
                     for lam, r, o, p in zip((0.01, 0.1, 1.0), rise_ms, overshoot_pct,
                                             (40, 50, 65), strict=True)]}


@pytest.mark.parametrize("rise, over, appears, missing", [
    ((42, 48, 70), (0.3, 0.3, 0.3), True, ""),
    ((13, 21, 56), (0.3, 0.3, 0.3), False, "within"),
    ((42, 48, 70), (2.0, 0.3, 0.3), False, "overshoot"),
    ((48, 42, 70), (0.3, 0.3, 0.3), False, "grow"),
])
def test_table3_needs_the_trend_the_overshoot_and_the_magnitude(rise, over, appears, missing):
    res = synthetic_results()
    res["table3"] = _table3(rise, over)
    v = judge_all(res)["table3"]
    assert v["appears"] is appears
    assert missing in v.get("missing", "")


def test_fig8_needs_all_three_parts():
    res = synthetic_results()
    laws = {"none": {"finite": True, "stable": True, "steady_state_error_N": [1.2, -1.0]},
            "weights_and_biases": {"finite": True, "stable": False,
                                   "steady_state_error_N": [0.0, 0.0]},
            "biases_only": {"finite": True, "stable": True, "steady_state_error_N": [1e-3, 0.0]}}
    res["fig8"] = {"laws": copy.deepcopy(laws)}
    assert judge_all(res)["fig8"]["appears"] is True
    laws["weights_and_biases"]["stable"] = True  # the full update holds the reference here
    res["fig8"] = {"laws": laws}
    v = judge_all(res)["fig8"]
    assert v["appears"] is False and "every weight" in v["missing"]


def test_imbalance_verdicts_use_the_stated_ratio():
    res = synthetic_results()
    ratio = THRESHOLDS["imbalance_ratio"]
    maps = {"nnmpc": {"abs_difference_MPa": 0.02}, "adaptive": {"abs_difference_MPa": 0.0}}
    res["fig13"] = {"mismatch": {"maps": maps}}
    assert judge_all(res)["fig13"]["appears"] is True
    maps["adaptive"]["abs_difference_MPa"] = 0.02 / (ratio * 1.01)  # a reduction of 5.05x
    assert judge_all(res)["fig13"]["appears"] is True
    maps["adaptive"]["abs_difference_MPa"] = 0.02 / 3.0  # 3x: weaker than the paper's ~10x
    v = judge_all(res)["fig13"]
    assert v["appears"] is False and v["missing"].startswith("weaker: 3.0x")


@settings(max_examples=examples(60), deadline=None)
@given(std=st.floats(0.0, 1.0), ada=st.floats(0.0, 1.0))
def test_fig13_and_table5_appear_exactly_at_a_reduction_of_the_ratio(std, ada):
    res = synthetic_results()
    ratio = THRESHOLDS["imbalance_ratio"]
    res["fig13"] = {"mismatch": {"maps": {"nnmpc": {"abs_difference_MPa": std},
                                          "adaptive": {"abs_difference_MPa": ada}}}}
    res["table5"] = {"mismatch": {"rows": {"nnmpc": {"difference_um": -std},
                                           "adaptive": {"difference_um": ada}}}}
    verdicts = judge_all(res)
    for key in ("fig13", "table5"):
        v = verdicts[key]
        assert v["appears"] is (std > 0 and std >= ratio * ada), (key, v)
        if not v["appears"]:
            assert v["missing"]
