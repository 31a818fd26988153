"""Metrics are pure functions of a SimResult; the comparison and the settle phase."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexmpc.control import ConstantController, ControllerInfo
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import ConstantReference, SimResult, simulate_closed_loop
from flexmpc.sim.metrics import (
    max_abs_error_N,
    rmse_N,
    solve_time_us,
    status_counts,
    steady_state_error_N,
    step_response_metrics,
    summary,
)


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


def test_rmse_steady_state_and_max_error():
    n = 1000  # 10 s
    r = np.full((n, 2), 12.0)
    y = r.copy()
    y[:, 0] -= 0.1  # inner reads 0.1 N low throughout
    y[-200:, 1] += 0.05  # outer reads 0.05 N high in the last 2 s
    y[10, 0] = 11.0
    res = make_result(y, r)
    np.testing.assert_allclose(rmse_N(res)[1], np.sqrt(200 * 0.05**2 / n))
    np.testing.assert_allclose(steady_state_error_N(res), [0.1, -0.05], atol=1e-12)
    np.testing.assert_allclose(max_abs_error_N(res), [1.0, 0.05])


def test_overshoot_and_rise_time_of_a_known_response():
    n = 400
    r = np.full((n, 2), 10.0)
    r[100:] = 12.0
    y = np.full((n, 2), 10.0)
    # linear rise over 10 samples from k=100, overshoot to 12.2 at k=110, then 12
    y[100:111, :] = 10.0 + np.linspace(0.0, 2.2, 11)[:, None]
    y[111:] = 12.0
    over, rise = step_response_metrics(make_result(y, r))
    np.testing.assert_allclose(over, 10.0, atol=1e-9)
    # 10 % (10.2 N) first at sample 101, 90 % (11.8 N) first at sample 109 -> 80 ms
    np.testing.assert_allclose(rise, 80.0)


def test_no_step_gives_undefined_overshoot():
    res = make_result(np.full((300, 2), 12.0), np.full((300, 2), 12.0))
    over, rise = step_response_metrics(res)
    assert np.all(np.isnan(over)) and np.all(np.isnan(rise))
    assert summary(res)["overshoot_pct"] == [None, None]


def test_solve_time_and_status_counts():
    times = np.array([1, 2, 3, 4, 100]) * 1e-6
    res = make_result(np.full((5, 2), 1.0), np.full((5, 2), 1.0), times=times,
                      statuses=["ok", "ok", "max_iter", "ok", "ok"])
    st = solve_time_us(res)
    assert st["median"] == pytest.approx(3.0)
    assert st["max"] == pytest.approx(100.0)
    assert 4.0 < st["p99"] <= 100.0
    assert status_counts(res) == {"ok": 4, "max_iter": 1}


def test_summary_is_json_with_the_issue_keys():
    res = make_result(np.full((300, 2), 12.0), np.full((300, 2), 12.1))
    s = summary(res)
    for key in ("rmse_N", "rmse_mean_N", "steady_state_error_N", "overshoot_pct", "rise_time_ms",
                "max_abs_error_N", "solve_time_us", "status_counts"):
        assert key in s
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
