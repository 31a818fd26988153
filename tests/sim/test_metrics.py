"""Metrics are pure functions of a SimResult; the comparison and the settle phase."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.control import ConstantController, ControllerInfo
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import ConstantReference, SimResult, simulate_closed_loop
from flexmpc.sim.metrics import (
    SETTLE_BAND_MIN_N,
    SOLVE_TIME_WARMUP_STEPS,
    STEADY_STATE_WINDOW_S,
    STEP_LEAD_S,
    error_metrics,
    input_metrics,
    max_abs_error_N,
    mean_force_N,
    peak_to_peak_force_N,
    rmse_N,
    settles_within,
    solve_time_us,
    status_counts,
    steady_state_error_N,
    step_response,
    step_response_metrics,
    step_settling,
    summary,
    tracking_metrics,
)
from tests.conftest import examples


def make_result(y, r, *, dt=0.01, times=None, statuses=None):
    n = len(y)
    infos = tuple(
        ControllerInfo(solve_time_s=(times[k] if times is not None else 1e-5),
                       status=(statuses[k] if statuses is not None else "ok"))
        for k in range(n)
    )
    return SimResult(time_s=np.arange(n) * dt, y_N=np.asarray(y, float),
                     u_V=np.zeros((n, 2)), reference_N=np.asarray(r, float), true_force_N=None,
                     info=infos)


def test_each_tracking_metric_on_a_hand_computed_record():
    # 3 s at 10 ms: inner reads 0.3 N low throughout, outer 0.4 N high; in the last 0.5 s the
    # outer end reads 0.2 N high instead; one spike of the inner end at t = 0.5 s.
    n = 300
    t = np.arange(n) * 0.01
    r = np.full((n, 2), 12.0)
    y = r + [-0.3, 0.4]
    y[-50:, 1] = 12.2
    y[50, 0] = 11.0
    m = tracking_metrics(t, y, r, skip_s=1.0)
    # after 1 s: 200 samples; inner error 0.3 each; outer -0.4 (150) and -0.2 (50)
    outer_rmse = np.sqrt((150 * 0.16 + 50 * 0.04) / 200)
    np.testing.assert_allclose(m["rmse_N"], [0.3, outer_rmse])
    # the paper's average RMSE: the mean of the two ends' RMSEs, not the RMS pooled over both
    assert m["rmse_mean_N"] == pytest.approx((0.3 + outer_rmse) / 2)
    assert m["rmse_mean_N"] < np.sqrt((0.3**2 + outer_rmse**2) / 2)
    np.testing.assert_allclose(m["max_abs_error_N"], [0.3, 0.4])  # the spike is skipped
    np.testing.assert_allclose(m["mean_force_N"], [11.7, (150 * 12.4 + 50 * 12.2) / 200])
    np.testing.assert_allclose(m["peak_to_peak_force_N"], [0.0, 0.2], atol=1e-12)
    # last STEADY_STATE_WINDOW_S = 1 s: 100 samples, outer -0.4 (50) and -0.2 (50)
    assert STEADY_STATE_WINDOW_S == 1.0
    np.testing.assert_allclose(m["steady_state_error_N"], [0.3, -0.3])
    np.testing.assert_allclose(m["late_rms_error_N"], [0.3, np.sqrt((0.16 + 0.04) / 2)])
    assert m["n_samples"] == n and m["finite"] is True
    # no skip: the spike counts
    m0 = tracking_metrics(t, y, r)
    np.testing.assert_allclose(m0["max_abs_error_N"], [1.0, 0.4])
    np.testing.assert_allclose(m0["rmse_N"][0], np.sqrt((299 * 0.09 + 1.0) / n))
    # a shorter window sees only the last level
    np.testing.assert_allclose(tracking_metrics(t, y, r, window_s=0.5)["steady_state_error_N"],
                               [0.3, -0.2])
    assert "rmse_true_force_N" not in m
    mt = tracking_metrics(t, y, r, true_force_N=r - 0.1)
    np.testing.assert_allclose(mt["rmse_true_force_N"], [0.1, 0.1])
    json.dumps(m, allow_nan=False)


def test_error_metrics_count_only_the_chosen_rows():
    y = np.array([[12.0, 11.0], [np.nan, 11.0], [11.0, 12.0], [13.0, 12.5]])
    r = np.full((4, 2), 12.0)
    rows = np.array([True, False, True, False])
    m = error_metrics(y, r, rows)
    assert m["n_samples"] == 2
    np.testing.assert_allclose(m["rmse_N"], [np.sqrt(0.5), np.sqrt(0.5)])
    np.testing.assert_allclose(m["max_abs_error_N"], [1.0, 1.0])
    np.testing.assert_allclose(m["mean_force_N"], [11.5, 11.5])
    np.testing.assert_allclose(m["peak_to_peak_force_N"], [1.0, 1.0])
    empty = error_metrics(y, r, np.zeros(4, dtype=bool))
    assert empty["n_samples"] == 0 and empty["rmse_N"] == [None, None]
    # every row: the non-finite reading makes the inner figures undefined
    assert error_metrics(y, r)["rmse_N"][0] is None


def test_the_simresult_functions_are_the_array_metrics():
    rng = np.random.default_rng(1)
    y = 12.0 + 0.1 * rng.standard_normal((400, 2))
    r = np.full((400, 2), 12.0)
    r[200:] = 13.0
    res = make_result(y, r)
    m = tracking_metrics(res.time_s, res.y_N, res.reference_N, skip_s=0.5)
    np.testing.assert_allclose(rmse_N(res, skip_s=0.5), m["rmse_N"])
    np.testing.assert_allclose(max_abs_error_N(res, skip_s=0.5), m["max_abs_error_N"])
    np.testing.assert_allclose(mean_force_N(res, skip_s=0.5), m["mean_force_N"])
    np.testing.assert_allclose(peak_to_peak_force_N(res, skip_s=0.5), m["peak_to_peak_force_N"])
    np.testing.assert_allclose(steady_state_error_N(res), m["steady_state_error_N"])
    s = summary(res, skip_s=0.5)
    for key, value in m.items():
        assert s[key] == value, key


def test_overshoot_and_rise_time_of_a_known_response():
    n = 400
    t = np.arange(n) * 0.01
    r = np.full((n, 2), 10.0)
    r[100:] = 12.0
    y = np.full((n, 2), 10.0)
    # linear rise of 0.22 N per sample from k=100 to 12.2 N at k=110, then 12 N
    y[100:111, :] = 10.0 + np.linspace(0.0, 2.2, 11)[:, None]
    y[111:] = 12.0
    over, rise = step_response_metrics(make_result(y, r))
    np.testing.assert_allclose(over, 10.0, atol=1e-9)
    # f = 0.11 (k - 100): 10 % at k = 100.909, 90 % at k = 108.182 (interpolated) -> 72.73 ms;
    # the step is at k = 100 (1.0 s), so 90 % is reached 81.82 ms after it
    np.testing.assert_allclose(rise, (0.9 - 0.1) / 0.11 * 10.0)
    m = step_response(t, y, r)
    np.testing.assert_allclose(m["time_to_90_ms"], 0.9 / 0.11 * 10.0)
    # a downward step the same way round
    m_down = step_response(t, 22.0 - y, 22.0 - r)
    np.testing.assert_allclose(m_down["overshoot_pct"], 10.0, atol=1e-9)
    np.testing.assert_allclose(m_down["rise_time_ms"], (0.9 - 0.1) / 0.11 * 10.0)


def test_a_previewing_response_counts_from_before_the_step():
    t = np.arange(0, 1, 0.01)
    r = np.where(t < 0.5, 0.0, 1.0)[:, None].repeat(2, axis=1)
    # starts 0.05 s early, linear to 1.0 at 0.05 s after the step
    y = np.clip((t - 0.45) / 0.1, 0.0, 1.0)[:, None].repeat(2, axis=1)
    m = step_response(t, y, r)
    np.testing.assert_allclose(m["rise_time_ms"], 80.0)
    np.testing.assert_allclose(m["time_to_90_ms"], 40.0)
    np.testing.assert_allclose(m["overshoot_pct"], 0.0)


def test_input_travel_and_saturation():
    t = np.arange(300) * 0.01
    u = np.zeros((300, 2))
    u[-100:, 0] = np.tile([1.0, -1.0], 50)  # last 1 s: 99 moves of 2 V at the inner end
    u[:30, 1] = 4.0  # outer end at its upper limit for the first 30 samples
    m = input_metrics(t, u, limits_V=np.array([[-5.0, 5.0], [-3.0, 4.0]]))
    np.testing.assert_allclose(m["late_input_travel_V"], [99 * 2.0, 0.0])
    assert m["saturated_fraction"] == pytest.approx(30 / 300)
    assert "saturated_fraction" not in input_metrics(t, u)


def test_true_force_overshoot_is_measured_on_the_true_force():
    n = 400
    r = np.full((n, 2), 10.0)
    r[100:] = 12.0
    y = np.full((n, 2), 10.0)
    y[100:] = 12.0  # the filtered reading: no overshoot
    true = y.copy()
    true[102:106] = 13.0  # the stamp overdriven by 1 N for 40 ms
    res = make_result(y, r)
    res = SimResult(res.time_s, res.y_N, res.u_V, res.reference_N, true, res.info)
    np.testing.assert_allclose(step_response_metrics(res)[0], 0.0)
    np.testing.assert_allclose(step_response_metrics(res, true_force=True)[0], 50.0)
    assert summary(res)["overshoot_true_force_pct"] == [50.0, 50.0]
    assert "overshoot_true_force_pct" not in summary(make_result(y, r))


def test_no_step_gives_undefined_overshoot():
    res = make_result(np.full((300, 2), 12.0), np.full((300, 2), 12.0))
    over, rise = step_response_metrics(res)
    assert np.all(np.isnan(over)) and np.all(np.isnan(rise))
    assert summary(res)["overshoot_pct"] == [None, None]


def test_solve_time_leaves_out_the_warm_up_and_status_counts():
    times = np.array([500, 400] + [1] * (SOLVE_TIME_WARMUP_STEPS - 2) + [1, 2, 3, 4, 100]) * 1e-6
    statuses = ["ok"] * times.size
    statuses[-3] = "max_iter"
    res = make_result(np.full((times.size, 2), 1.0), np.full((times.size, 2), 1.0), times=times,
                      statuses=statuses)
    st = solve_time_us(res)
    assert st["median"] == pytest.approx(3.0)
    assert st["max"] == pytest.approx(100.0)
    assert 4.0 < st["p99"] <= 100.0
    assert status_counts(res) == {"ok": times.size - 1, "max_iter": 1}


def test_summary_is_json_and_holds_every_metric():
    res = make_result(np.full((300, 2), 12.0), np.full((300, 2), 12.1))
    s = summary(res, limits_V=np.array([[-1.0, 7.0], [-3.0, 4.0]]))
    np.testing.assert_allclose(s["rmse_N"], [0.1, 0.1])
    np.testing.assert_allclose(s["steady_state_error_N"], [0.1, 0.1])
    assert s["saturated_fraction"] == 0.0 and s["late_input_travel_V"] == [0.0, 0.0]
    assert s["status_counts"] == {"ok": 300} and s["finite"] is True
    json.dumps(s, allow_nan=False)


def test_settle_phase_is_not_recorded_and_starts_at_the_set_point():
    twin = FlexurePrinterTwin(seed=0)
    from flexmpc.control import PIDController

    res = simulate_closed_loop(twin, PIDController(), ConstantReference(level_N=11.0), 2.0,
                               seed=0, settle_s=1.0)
    assert res.time_s.size == 200
    assert np.all(np.abs(res.y_N[0] - 11.0) < 0.2)
    with pytest.raises(InputError, match="settle_s"):
        simulate_closed_loop(twin, ConstantController([4.75, 1.0]), ConstantReference(), 1.0,
                             settle_s=-1.0)


# ------------------------------------------------------------- settling into the step's band
def _steps_record(levels, hold_n=200, dt=0.01):
    r = np.repeat(np.asarray(levels, float), hold_n)
    t = np.arange(r.size) * dt
    return t, np.column_stack([r, r])


def test_settling_time_of_a_constructed_error():
    # steps 12 -> 14 (band 0.2 N) and 14 -> 13 (band 0.1 N, the floor); the error is 0.5 N for
    # 30 samples after the first step, 0.15 N for 50 after the second, then 0.05 N
    t, r = _steps_record([12.0, 14.0, 13.0])
    y = r - 0.05
    y[200:230] = r[200:230] - 0.5
    y[400:450, 1] = r[400:450, 1] + 0.15
    steps = step_settling(t, y, r, filter_s=0.0)
    assert [(s["time_s"], s["end"]) for s in steps] == [(2.0, 0), (2.0, 1), (4.0, 0), (4.0, 1)]
    assert [s["band_N"] for s in steps] == pytest.approx([0.2, 0.2, 0.1, 0.1])
    assert [s["settling_time_s"] for s in steps] == pytest.approx([0.3, 0.3, 0.0, 0.5])
    assert settles_within(t, y, r, 0.5, filter_s=0.0)
    assert not settles_within(t, y, r, 0.49, filter_s=0.0)
    # the 50 ms trailing mean is back in the band once it holds at most 1 (then 3) of the
    # excursion's readings
    filtered = step_settling(t, y, r)
    assert [s["settling_time_s"] for s in filtered] == pytest.approx([0.33, 0.33, 0.0, 0.51])


def test_one_noisy_reading_does_not_leave_the_band_but_a_lasting_excursion_does():
    t, r = _steps_record([12.0, 14.0])
    y = r.copy()
    y[300, 0] += 0.5    # one reading, 2.5x the band: its 50 ms mean is 0.1 N
    y[320:330, 1] += 0.5  # ten readings
    steps = step_settling(t, y, r)
    assert steps[0]["settling_time_s"] == 0.0
    assert steps[1]["settling_time_s"] == pytest.approx(1.32)
    assert step_settling(t, y, r, filter_s=0.0)[0]["settling_time_s"] == pytest.approx(1.01)


def test_an_error_outside_the_band_at_the_segment_end_never_settled():
    t, r = _steps_record([12.0, 14.0, 12.0])
    y = r.copy()
    lead = int(round(STEP_LEAD_S / 0.01))
    y[400 - lead - 1, 0] += 0.5   # the last sample of the first step's segment
    y[400 - lead + 5, 1] += 0.5   # within the lead before the next step: not counted
    y[-1, 1] = np.nan             # a non-finite reading is outside every band
    steps = step_settling(t, y, r, filter_s=0.0)
    assert np.isnan(steps[0]["settling_time_s"])
    assert steps[1]["settling_time_s"] == 0.0
    assert np.isnan(steps[3]["settling_time_s"])
    assert not settles_within(t, y, r, 10.0, filter_s=0.0)
    assert np.isnan(step_settling(t, y, r)[3]["settling_time_s"])  # nan stays in the mean


def test_a_reference_without_a_step_settles_trivially():
    t = np.arange(300) * 0.01
    r = np.full((300, 2), 12.0)
    assert step_settling(t, r + 1.0, r) == []
    assert settles_within(t, r + 1.0, r, 1.0)


_levels = st.lists(st.floats(2.0, 30.0), min_size=2, max_size=5).filter(
    lambda v: all(abs(a - b) > 0.6 for a, b in zip(v, v[1:], strict=False)))


@settings(max_examples=examples(60), deadline=None)
@given(levels=_levels, settle_n=st.integers(0, 150), offset=st.floats(-5.0, 5.0),
       seed=st.integers(0, 2**16))
def test_settling_time_is_the_end_of_the_last_excursion(levels, settle_n, offset, seed):
    # the error leaves the band (by 2x the band) for settle_n samples after each step, then
    # stays within half the band: the settling time is settle_n periods, whatever the levels,
    # an offset of both signals, or the noise inside the band
    t, r = _steps_record(levels)
    rng = np.random.default_rng(seed)
    ks = np.nonzero(np.abs(np.diff(r[:, 0])) > 0.5)[0] + 1
    y = r.copy()
    for i, k in enumerate(ks):
        band = max(0.1 * abs(r[k, 0] - r[k - 1, 0]), SETTLE_BAND_MIN_N)
        end = ks[i + 1] if i + 1 < ks.size else r.shape[0]
        y[k:end] += rng.uniform(-0.5, 0.5, (end - k, 2)) * band
        y[k:k + settle_n] += 2.0 * band
    steps = step_settling(t, y + offset, r + offset, filter_s=0.0)
    assert len(steps) == 2 * ks.size
    for s in steps:
        assert s["settling_time_s"] == pytest.approx(settle_n * 0.01, abs=1e-9)
    assert settles_within(t, y, r, settle_n * 0.01, filter_s=0.0)
    assert settles_within(t, y, r, 1.0, filter_s=0.0) == (settle_n <= 100)
    # the trailing mean lags the raw error by at most its length less one period
    for raw, filt in zip(steps, step_settling(t, y, r), strict=True):
        assert filt["settling_time_s"] <= raw["settling_time_s"] + 0.04 + 1e-9


@settings(max_examples=examples(60), deadline=None)
@given(levels=_levels, seed=st.integers(0, 2**16), grow=st.floats(1.0, 3.0))
def test_a_larger_error_never_settles_sooner(levels, seed, grow):
    t, r = _steps_record(levels, hold_n=120)
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, 0.1, r.shape) * np.exp(-rng.uniform(0, 5) * (t % 1.2))[:, None]
    a = step_settling(t, r - e, r, filter_s=0.0)
    b = step_settling(t, r - grow * e, r, filter_s=0.0)
    for sa, sb in zip(a, b, strict=True):
        ta = np.inf if np.isnan(sa["settling_time_s"]) else sa["settling_time_s"]
        tb = np.inf if np.isnan(sb["settling_time_s"]) else sb["settling_time_s"]
        assert tb >= ta
