"""The chain from data: the dominant lag against the twin's truth, the sensor's share from a
stated source only, and the model file (version 4) that records both."""

from __future__ import annotations

import dataclasses
import json
import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.conftest import examples

from flexmpc.errors import InputError
from flexmpc.ident import NarxConfig, NarxNet, excitation_data, identify_on_data
from flexmpc.ident.chain import check_sensor_filter_s, data_sensor_filter, describe_chain
from flexmpc.ident.delay import estimate_loop_delay
from flexmpc.ident.lag import RESOLUTION_PERIODS, estimate_dominant_lag, lag_step_fraction
from flexmpc.ident.model_io import FORMAT_VERSION, read_narx, save_narx
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.params import plant_variant

QUICK = NarxConfig(max_iter=5, restarts=1, seed=0)
N_SAMPLES = 3000


def _record(params, seed):
    return excitation_data(FlexurePrinterTwin(params, seed=seed), n_samples=N_SAMPLES, seed=seed)


def _rise_63_s(params) -> float:
    """The twin's own truth, from its physics: time from a command step to 63.2 % of the
    reading's change, simulated at a 0.1 ms period without disturbances, quantisation or I/O
    delay (the load-cell filter is then its continuous-time self)."""
    fine = dataclasses.replace(params, disturbances=False, loadcell_resolution_N=0.0,
                               control_period_s=1e-4, substeps_per_period=1,
                               command_delay_periods=0)
    twin = FlexurePrinterTwin(fine, seed=0)
    y0 = twin.reset(u0_V=np.array([4.5, 1.0]))[0]
    y = np.array([twin.step(np.array([5.0, 1.0]))[0] for _ in range(3000)])
    frac = (y - y0) / (y[-1] - y0)
    return (int(np.argmax(frac >= 1.0 - math.exp(-1.0))) + 1) * fine.control_period_s


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("filter_s, extra_delay", [(0.02, 0), (0.01, 0), (0.04, 1)])
def test_the_lag_is_the_load_cell_filter_within_20_percent(filter_s, extra_delay, seed):
    p = plant_variant("calibrated")
    p = dataclasses.replace(p, loadcell_filter_time_constant_s=filter_s,
                            command_delay_periods=p.command_delay_periods + extra_delay)
    data = _record(p, seed)
    d = estimate_loop_delay(data.u, data.y)
    assert d == p.loop_delay_periods
    lag = estimate_dominant_lag(data.u, data.y, loop_delay_periods=d, period_s=data.period_s)
    assert lag.resolved == (True, True)
    for v in lag.lag_s:
        assert abs(v - filter_s) <= 0.2 * filter_s, (lag.lag_s, filter_s)


def test_the_calibrated_lag_agrees_with_the_twins_step_physics():
    p = plant_variant("calibrated")
    truth_s = _rise_63_s(p)
    assert 0.8 * 0.02 <= truth_s <= 0.02  # the stage's overshoot shortens the filter's rise
    data = _record(p, 0)
    lag = estimate_dominant_lag(data.u, data.y, loop_delay_periods=2, period_s=data.period_s)
    for v in lag.lag_s:
        assert abs(v - truth_s) <= 0.2 * truth_s


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_fast_twins_lag_is_below_the_resolution_as_its_physics_is(seed):
    p = plant_variant("fast")
    data = _record(p, seed)
    d = estimate_loop_delay(data.u, data.y)
    assert d == 1
    lag = estimate_dominant_lag(data.u, data.y, loop_delay_periods=d, period_s=data.period_s)
    resolution_s = RESOLUTION_PERIODS * data.period_s
    assert lag.resolution_s == pytest.approx(resolution_s)
    assert lag.resolved == (False, False)
    # its slowest first-order element is the amplifier; the stage rises in about 1.4 ms
    assert p.loadcell_filter_time_constant_s == 0.0
    assert p.amplifier_time_constant_s < _rise_63_s(p) < resolution_s


def test_a_first_order_lag_behind_a_delay_is_recovered_from_noisy_data():
    rng = np.random.default_rng(3)
    n, T, d, tau = 3000, 0.01, 3, 0.035
    u = np.repeat(rng.uniform([4.0, 0.5], [5.5, 1.5], size=(n // 50, 2)), 50, axis=0)
    gains = np.array([[4.2, 1.4], [1.2, 4.4]])
    a = math.exp(-T / tau)
    y = np.zeros((n, 2))
    x = gains @ u[0]
    for k in range(n):
        if k >= d:
            x = a * x + (1.0 - a) * (gains @ u[k - d])
        y[k] = x
    y += 0.015 * rng.standard_normal(y.shape)
    lag = estimate_dominant_lag(u, y, loop_delay_periods=d, period_s=T)
    np.testing.assert_allclose(lag.lag_s, tau, rtol=0.05)
    np.testing.assert_allclose(lag.step_response[:, :, -1], gains, rtol=0.05)
    np.testing.assert_allclose(lag.step_response[0, 0] / gains[0, 0],
                               lag_step_fraction(tau, T, lag.step_response.shape[2]), atol=0.03)


def test_bad_records_are_refused_by_name():
    rng = np.random.default_rng(0)
    u = rng.uniform(4.0, 5.0, size=(2000, 2))
    y = rng.standard_normal((2000, 2))
    with pytest.raises(InputError, match="loop_delay_periods"):
        estimate_dominant_lag(u, y, loop_delay_periods=0, period_s=0.01)
    with pytest.raises(InputError, match="period_s"):
        estimate_dominant_lag(u, y, loop_delay_periods=1, period_s=float("nan"))
    with pytest.raises(InputError, match="u_V and y_N"):
        estimate_dominant_lag(u[:100], y[:100], loop_delay_periods=1, period_s=0.01)
    with pytest.raises(InputError, match="finite"):
        estimate_dominant_lag(u, np.where(np.arange(2000)[:, None] == 7, np.nan, y),
                              loop_delay_periods=1, period_s=0.01)
    with pytest.raises(InputError, match="both commands"):
        estimate_dominant_lag(np.column_stack([u[:, 0], u[:, 0]]), y, loop_delay_periods=1,
                              period_s=0.01)


# ---------------------------------------------------------------- the sensor's share: a source
def test_the_sensor_share_comes_from_the_twin_the_option_or_nowhere(caplog):
    cal = _record(plant_variant("calibrated"), 0)
    assert data_sensor_filter(cal) == {"sensor_filter_s": 0.02, "sensor_filter_source": "twin"}
    with caplog.at_level(logging.WARNING, logger="flexmpc.ident"):
        stated = data_sensor_filter(cal, 0.03)
    assert stated == {"sensor_filter_s": 0.03, "sensor_filter_source": "option"}
    assert "not the twin's own" in caplog.text
    from_file = dataclasses.replace(cal, source={**cal.source, "file": "log.parquet"})
    assert data_sensor_filter(from_file) == {"sensor_filter_s": None,
                                             "sensor_filter_source": "unknown"}
    assert data_sensor_filter(from_file, 0.0) == {"sensor_filter_s": 0.0,
                                                  "sensor_filter_source": "option"}


@settings(max_examples=examples(40), deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.text(),
                 st.none()))
def test_the_sensor_filter_is_refused_by_name_unless_a_number_in_range(value):
    ok = (isinstance(value, float) and math.isfinite(value) and 0.0 <= value <= 1.0)
    if ok:
        assert check_sensor_filter_s(value) == value
    else:
        with pytest.raises(InputError, match="sensor_filter_s must be a number in"):
            check_sensor_filter_s(value)


# ---------------------------------------------------------------- the model file, version 4
@pytest.fixture(scope="module")
def calibrated_fit():
    return identify_on_data(_record(plant_variant("calibrated"), 0), config=QUICK)


def test_the_model_file_round_trips_the_chain(calibrated_fit, tmp_path):
    path = save_narx(calibrated_fit.model, tmp_path / "m.npz")
    meta = read_narx(path).metadata
    assert meta["format_version"] == FORMAT_VERSION == 4
    assert meta["loop_delay_periods"] == 2
    assert meta["sensor_filter_s"] == 0.02 and meta["sensor_filter_source"] == "twin"
    assert meta["dominant_lag_resolution_s"] == pytest.approx(RESOLUTION_PERIODS * 0.01)
    assert all(abs(v - 0.02) <= 0.004 for v in meta["dominant_lag_s"])
    assert meta["dominant_lag_s"] == calibrated_fit.model.metadata_["dominant_lag_s"]
    loaded = NarxNet.load(path)
    assert loaded.metadata_["sensor_filter_source"] == "twin"
    assert describe_chain(meta).startswith("loop delay 2 period(s); dominant lag inner ")
    assert "sensor filter 20.0 ms (the twin's load-cell filter)" in describe_chain(meta)


def test_the_option_reaches_the_file_and_a_bad_one_fails_before_the_fit(tmp_path):
    data = _record(plant_variant("fast"), 1)
    res = identify_on_data(data, config=QUICK, sensor_filter_s=0.0)
    meta = read_narx(save_narx(res.model, tmp_path / "m.npz")).metadata
    assert (meta["sensor_filter_s"], meta["sensor_filter_source"]) == (0.0, "option")
    assert "(below what the sampling resolves)" in describe_chain(meta)
    with pytest.raises(InputError, match="sensor_filter_s must be a number in"):
        identify_on_data(data, config=QUICK, sensor_filter_s=-0.01)


def _rewrite(path, out, edit):
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(str(arrays["metadata"]))
    edit(meta)
    arrays["metadata"] = np.array(json.dumps(meta))
    with open(out, "wb") as fh:
        np.savez(fh, **arrays)
    return out


def test_older_files_read_with_the_chain_unknown(calibrated_fit, tmp_path):
    path = save_narx(calibrated_fit.model, tmp_path / "m.npz")

    def as_v3(meta):
        meta["format_version"] = 3
        for key in ("dominant_lag_s", "dominant_lag_resolution_s", "sensor_filter_s",
                    "sensor_filter_source"):
            del meta[key]

    meta = read_narx(_rewrite(path, tmp_path / "v3.npz", as_v3)).metadata
    assert meta["loop_delay_periods"] == 2
    assert meta["dominant_lag_s"] is None and meta["dominant_lag_resolution_s"] is None
    assert meta["sensor_filter_s"] is None and meta["sensor_filter_source"] == "unknown"
    assert describe_chain(meta) == ("loop delay 2 period(s); dominant lag unknown; sensor "
                                    "filter unknown (not stated)")


@pytest.mark.parametrize("key, value, match", [
    ("sensor_filter_source", "guessed", "sensor_filter_source"),
    ("sensor_filter_s", -0.1, "sensor_filter_s"),
    ("sensor_filter_s", 2.0, "sensor_filter_s"),
    ("dominant_lag_s", [0.02], "dominant_lag_s"),
    ("dominant_lag_s", [0.02, -1.0], "dominant_lag_s"),
    ("dominant_lag_resolution_s", None, "both null or both set"),
])
def test_a_version_4_file_with_a_bad_chain_is_refused(calibrated_fit, tmp_path, key, value,
                                                      match):
    path = save_narx(calibrated_fit.model, tmp_path / "m.npz")
    bad = _rewrite(path, tmp_path / "bad.npz", lambda meta: meta.__setitem__(key, value))
    with pytest.raises(InputError, match=match):
        read_narx(bad)


def test_an_unknown_source_carries_no_value(calibrated_fit, tmp_path):
    path = save_narx(calibrated_fit.model, tmp_path / "m.npz")
    bad = _rewrite(path, tmp_path / "bad.npz",
                   lambda meta: meta.__setitem__("sensor_filter_source", "unknown"))
    with pytest.raises(InputError, match="must be null when its source is unknown"):
        read_narx(bad)
