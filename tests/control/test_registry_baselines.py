"""The registry's baselines: tuned PID gains shipped as data, pid-ff, the robust box from the
identification residuals."""

from __future__ import annotations

import numpy as np

from flexmpc.control.registry import (
    CONTROLLER_NAMES,
    PID_GAINS_FILE,
    TABLE4_CONTROLLERS,
    make_controller,
    robust_box_N,
)
from flexmpc.tuning.pid_tuner import load_gains


def test_robust_box_is_the_models_multi_step_residual(model):
    box = robust_box_N(model)
    assert box == model.metadata_["metrics"]["multi_step_rmse_N"]["mean"]
    ctrl = make_controller("robust", model=model)
    assert ctrl.config.robust_bias_N == box
    # an explicit setting wins
    assert make_controller("robust", model=model,
                           config={"robust_bias_N": 0.2}).config.robust_bias_N == 0.2


def test_shipped_gains_are_a_tuning_run_and_build_both_pids():
    doc = load_gains(PID_GAINS_FILE)
    assert doc["command"].startswith("flexmpc tune-pid")
    assert "mean RMSE" in doc["objective"]["statement"]
    for name in ("pid", "pid-ff", "pid-2dof"):
        assert name in CONTROLLER_NAMES
        assert name in TABLE4_CONTROLLERS or name == "pid-2dof"
        ctrl = make_controller(name, input_limits_V=[[0, 7], [-3, 4]], control_period_s=0.01)
        entry = doc["controllers"][name]
        np.testing.assert_allclose(ctrl.config.ki_V_per_N_s, entry["gains"]["ki_V_per_N_s"])
        # the free search never ends above its start; the tuning under the requirements met
        # them (its start, the SIMC rules, may not)
        free = entry.get("unconstrained", entry)
        assert free["score_N"] <= entry["start_score_N"]
        if entry.get("tuned_under_requirement"):
            assert entry["delay_margin"]["meets_requirement"]
    assert make_controller("pid-ff").config.static_gain_N_per_V is not None
    cal = load_gains("calibrated")
    assert "--plant calibrated" in cal["command"] and cal["plant"] == "calibrated"
    assert load_gains("fast") == doc
    assert make_controller("pid").config.static_gain_N_per_V is None
