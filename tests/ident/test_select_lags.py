"""Choosing the NARX lag order by measurement (:func:`flexmpc.ident.select_lags`)."""

from __future__ import annotations

import pytest

from flexmpc.errors import InputError
from flexmpc.ident import NarxConfig, excitation_data, select_lags
from flexmpc.ident.excitation import PAPER_RANGES_V
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.params import plant_variant

CONFIG = NarxConfig(restarts=1, max_iter=40, seed=0)


@pytest.fixture(scope="module")
def calibrated_record():
    twin = FlexurePrinterTwin(plant_variant("calibrated"), seed=0)
    return excitation_data(twin, n_samples=5000, seed=0, ranges_V=PAPER_RANGES_V)


@pytest.fixture(scope="module")
def selected(calibrated_record):
    return select_lags(calibrated_record, (2, 4), config=CONFIG)


def test_the_chosen_order_has_the_smallest_validation_error_and_is_the_one_fitted(
        calibrated_record, selected):
    res, sel = selected
    scores = {int(k): v for k, v in sel["validation_multi_step_rmse_N"].items()}
    assert sel["chosen"] == min(scores, key=scores.get)
    assert res.model.config.n_u == res.model.config.n_y == sel["chosen"]
    assert res.metrics["lag_selection"] == sel
    assert res.model.metadata_["metrics"]["lag_selection"]["chosen"] == sel["chosen"]
    # the test split is the one identify_on_data keeps (never seen by the choice)
    assert res.test.n_samples == calibrated_record.n_samples - res.train.n_samples


def test_a_slower_signal_chain_wants_more_lags(selected):
    """Behind one period of delay and a 20 ms filter two lags cannot hold the state."""
    _, sel = selected
    scores = sel["validation_multi_step_rmse_N"]
    assert sel["chosen"] == 4 and scores["4"] < 0.9 * scores["2"]


@pytest.mark.parametrize("bad", [(), (0, 2), (2, 21), (2, 2)])
def test_bad_candidates_are_refused_naming_them(calibrated_record, bad):
    with pytest.raises(InputError, match="candidates"):
        select_lags(calibrated_record, bad, config=CONFIG)


def test_a_bad_validation_share_is_refused(calibrated_record):
    with pytest.raises(InputError, match="validation_fraction"):
        select_lags(calibrated_record, (2,), config=CONFIG, validation_fraction=0.9)
