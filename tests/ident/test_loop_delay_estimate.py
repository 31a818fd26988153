"""The loop delay of a record: estimated exactly on the twins, recorded in the model file,
and input lags shorter than it refused."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexmpc.errors import InputError
from flexmpc.ident import NarxConfig, excitation_data, identify_on_data
from flexmpc.ident.delay import estimate_loop_delay
from flexmpc.ident.identify import data_loop_delay
from flexmpc.ident.model_io import FORMAT_VERSION, read_narx, save_narx
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.params import plant_variant

QUICK = NarxConfig(max_iter=15, restarts=1, seed=0)


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
@pytest.mark.parametrize("extra", [0, 1, 3])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_estimate_is_the_twins_delay_exactly(variant, extra, seed):
    p = plant_variant(variant)
    p = dataclasses.replace(p, command_delay_periods=p.command_delay_periods + extra)
    data = excitation_data(FlexurePrinterTwin(p, seed=seed), n_samples=4000, seed=seed)
    assert estimate_loop_delay(data.u, data.y) == 1 + p.command_delay_periods


def test_an_unexcited_record_has_no_delay_to_find():
    rng = np.random.default_rng(0)
    u = np.tile([4.75, 1.0], (2000, 1))
    y = 12.0 + 0.03 * rng.standard_normal((2000, 2))
    with pytest.raises(InputError, match="no command lag"):
        estimate_loop_delay(u, y)


def test_the_model_file_carries_the_delay_and_lags_shorter_are_refused(tmp_path):
    p = plant_variant("calibrated")  # d = 2
    data = excitation_data(FlexurePrinterTwin(p, seed=0), n_samples=3000, seed=0)
    assert data_loop_delay(data) == {"periods": 2, "recorded": 2, "estimated": 2}
    with pytest.raises(InputError, match=r"lags \(n_u\) 1 is shorter than the record's loop "
                                         r"delay of 2"):
        identify_on_data(data, config=dataclasses.replace(QUICK, n_u=1, n_y=1))
    res = identify_on_data(data, config=dataclasses.replace(QUICK, n_u=2, n_y=2))
    path = save_narx(res.model, tmp_path / "m.npz")
    f = read_narx(path)
    assert f.metadata["loop_delay_periods"] == 2 and f.metadata["format_version"] == FORMAT_VERSION
    assert res.metrics["loop_delay"] == {"periods": 2, "recorded": 2, "estimated": 2}


def test_a_record_from_a_file_gets_the_estimate():
    data = excitation_data(FlexurePrinterTwin(plant_variant("fast"), seed=0), n_samples=3000,
                           seed=0)
    data.source.pop("plant_params")
    data.source.pop("loop_delay_periods")
    assert data_loop_delay(data) == {"periods": 1, "recorded": None, "estimated": 1}
    data.source["loop_delay_periods"] = "two"  # a broken file's metadata is not trusted
    assert data_loop_delay(data)["recorded"] is None
