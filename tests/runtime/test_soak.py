"""A short soak: simulated minutes of closed loop on the twin with random faults of every kind."""

from __future__ import annotations

from flexmpc.runtime.soak import run_soak


def test_short_soak_with_random_faults():
    r = run_soak(600.0, seed=3, fault_rate_per_s=0.05)
    assert r["periods"] + r["skipped_periods"] == 60_000  # injected overruns skip periods
    assert r["faults_injected"] >= 10
    assert r["nonfinite_commands"] == 0
    assert r["limit_violations"] == 0
    assert r["rate_violations"] == 0
    assert r["max_abs_output_bias"] < 10.0
    assert r["state_share"]["RUNNING"] > 0.5, r["state_share"]
    assert r["transitions"] >= 2 * 5
    assert max(r["rmse_running_N"]) < 2.0
    assert r["rss_growth_MB"] < 20.0
