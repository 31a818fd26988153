"""The closed-loop PID tuner, its gains file, and ``flexmpc tune-pid``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexmpc.cli import main
from flexmpc.control.pid import PIDConfig
from flexmpc.errors import InputError
from flexmpc.tuning.pid_tuner import (
    TuningObjective,
    gains_configs,
    gains_document,
    load_gains,
    static_gain_matrix,
    tune_pid_gains,
)


class LagPlant:
    """Two coupled first-order lags with gain matrix G (N/V), noise 0.01 N; a Plant."""

    control_period_s = 0.01
    input_limits_V = np.array([[0.0, 7.0], [-3.0, 4.0]])
    initial_command_V = np.array([4.75, 1.0])
    G = np.array([[4.0, 1.5], [1.2, 4.5]])

    def __init__(self, seed: int = 0, pole: float = 0.6) -> None:
        self.pole = pole
        self.reset(seed=seed)

    def reset(self, *, seed=None):
        self.rng = np.random.default_rng(seed)
        self.x = self.G @ self.initial_command_V
        return self.x.copy()

    def step(self, u):
        u = np.clip(u, self.input_limits_V[:, 0], self.input_limits_V[:, 1])
        self.x = self.pole * self.x + (1 - self.pole) * (self.G @ u)
        return self.x + 0.01 * self.rng.standard_normal(2)


def test_static_gain_matrix_measures_the_coupled_gain():
    g = static_gain_matrix(LagPlant(), seed=0)
    np.testing.assert_allclose(g, LagPlant.G, atol=0.08)


def test_tuning_lowers_the_objective_and_keeps_gains_non_negative():
    obj = TuningObjective(references=("step", "sine"), seeds=(0, 1), duration_s=3.0)
    res = tune_pid_gains(lambda s: LagPlant(seed=s), objective=obj, max_evaluations=40)
    for name in ("pid", "pid-ff"):
        r = res[name]
        assert r.score_N <= r.start_score_N
        assert r.evaluations <= 40
        for pair in (r.config.kp_V_per_N, r.config.ki_V_per_N_s, r.config.kd_V_s_per_N):
            assert min(pair) >= 0.0
    assert res["pid"].score_N < 0.9 * res["pid"].start_score_N  # SIMC start is improvable
    assert res["pid-ff"].config.static_gain_N_per_V is not None
    assert res["pid"].config.static_gain_N_per_V is None
    doc = json.loads(json.dumps(gains_document(res, obj, plant="lag", command="test")))
    cfgs = gains_configs(doc)
    assert PIDConfig.from_mapping(cfgs["pid-ff"]).static_gain_N_per_V is not None
    assert "mean RMSE" in doc["objective"]["statement"]


def test_bad_objective_and_controllers_are_refused():
    with pytest.raises(InputError, match="settle_s"):
        TuningObjective(settle_s=-1.0)
    with pytest.raises(InputError, match="controllers"):
        tune_pid_gains(lambda s: LagPlant(seed=s), controllers=("pd",))


def test_a_variant_brings_its_own_shipped_gains():
    from flexmpc.tuning.pid_tuner import gains_for_plant

    assert gains_for_plant("calibrated") == "calibrated"
    assert load_gains(gains_for_plant("calibrated"))["plant"] == "calibrated"
    assert gains_for_plant("fast") is None and gains_for_plant(None) is None
    assert gains_for_plant("mismatch.toml") is None


def test_a_loop_brings_the_gains_tuned_for_its_delay():
    from flexmpc.plant.params import plant_variant
    from flexmpc.tuning.pid_tuner import gains_for_loop_delay, pid_configs_for_loop

    d_cal = plant_variant("calibrated").loop_delay_periods
    assert gains_for_loop_delay(d_cal) == "calibrated"
    assert gains_for_loop_delay(plant_variant("fast").loop_delay_periods) is None
    assert gains_for_loop_delay(None) is None and gains_for_loop_delay(9) is None
    shipped = load_gains("calibrated")["controllers"]["pid"]["gains"]
    cfg = pid_configs_for_loop(d_cal)["pid"]
    assert all(cfg[k] == v for k, v in shipped.items() if k in cfg)
    assert pid_configs_for_loop(None) == {}


def test_load_gains_refuses_other_files(tmp_path):
    f = tmp_path / "g.json"
    f.write_text('{"a": 1}')
    with pytest.raises(InputError, match="not a gains file"):
        load_gains(f)
    f.write_text('{"kind": "flexmpc-pid-gains", "controllers": {"pid": {"gains": '
                 '{"ki_V_per_N_s": [-1, 2]}}}}')
    with pytest.raises(InputError, match="ki_V_per_N_s"):
        load_gains(f)
    with pytest.raises(InputError, match="does not exist"):
        load_gains(tmp_path / "none.json")


def test_cli_tune_pid_writes_a_gains_file_compare_reads(tmp_path, capsys):
    out = tmp_path / "gains.json"
    args = ["tune-pid", "--json", str(out), "--controllers", "pid", "--seeds", "0",
            "--references", "step", "--duration-s", "1", "--max-evaluations", "3"]
    assert main(args) == 0
    doc = load_gains(out)
    assert doc["command"].startswith("flexmpc tune-pid --json ")
    assert "--max-evaluations 3" in doc["command"]
    assert set(doc["controllers"]) == {"pid"}
    assert main(args) == 2  # never overwrites
    assert "exists" in capsys.readouterr().err
    bad = ["tune-pid", "--json", str(tmp_path / "x.json"), "--controllers", "pd"]
    assert main(bad) == 2
    assert main(["tune-pid", "--json", str(tmp_path / "y.json"), "--plant", "slow"]) == 2


class ResonantPlant(LagPlant):
    """A lightly damped second-order contact force behind the same gain matrix (poles
    0.9 +- 0.3i per period): a quick loop overshoots; the plant reports its true force."""

    def reset(self, *, seed=None):
        self.rng = np.random.default_rng(seed)
        self.x = self.G @ self.initial_command_V
        self.v = np.zeros(2)
        return self.x.copy()

    @property
    def true_contact_force_N(self) -> np.ndarray:
        return self.x.copy()

    def step(self, u):
        u = np.clip(u, self.input_limits_V[:, 0], self.input_limits_V[:, 1])
        target = self.G @ u
        self.v = 0.8 * self.v + 0.1 * (target - self.x)
        self.x = self.x + self.v
        return self.x + 0.01 * self.rng.standard_normal(2)


def test_the_overshoot_bound_is_met_and_the_free_tuning_reported_beside():
    obj = TuningObjective(references=("step",), seeds=(0,), duration_s=4.0)
    res = tune_pid_gains(lambda s: ResonantPlant(seed=s), objective=obj, max_evaluations=25,
                         controllers=("pid", "pid-2dof"), max_overshoot_pct=5.0,
                         preview_steps=4)
    pid = res["pid"]
    # the bound binds: the free tuning overshoots it, the tuning under it keeps within
    assert pid.unconstrained.overshoot_pct > 5.0
    assert pid.meets_requirement and pid.overshoot_pct <= 5.0
    assert pid.score_N >= pid.unconstrained.score_N
    for r in res.values():
        assert r.max_overshoot_pct == 5.0 and np.isfinite(r.unconstrained.overshoot_pct)
        if not r.meets_requirement:  # nothing evaluated met it: the free tuning, said so
            assert r.config == r.unconstrained.config and r.overshoot_pct > 5.0
    two = res["pid-2dof"].config
    assert two.preview_steps == 4 and two.static_gain_N_per_V is not None
    assert all(0.0 <= b <= 1.0 for b in two.setpoint_weight)
    assert 0.0 <= two.dominant_lag_s <= (4 - two.loop_delay_periods) * two.control_period_s
    doc = json.loads(json.dumps(gains_document(res, obj, plant="resonant", command="test")))
    assert doc["overshoot_requirement"]["max_overshoot_pct"] == 5.0
    entry = doc["controllers"]["pid-2dof"]
    assert "true_force_overshoot_pct" in entry and "unconstrained" in entry
    assert PIDConfig.from_mapping(gains_configs(doc)["pid-2dof"]).preview_steps == 4


def test_the_overshoot_bound_needs_a_step_and_a_sane_bound():
    with pytest.raises(InputError, match="max_overshoot_pct"):
        tune_pid_gains(lambda s: LagPlant(seed=s), max_overshoot_pct=30.0,
                       objective=TuningObjective(references=("sine",), seeds=(0,)))
    with pytest.raises(InputError, match="max_overshoot_pct"):
        tune_pid_gains(lambda s: LagPlant(seed=s), max_overshoot_pct=-1.0)


def test_the_feedforward_gain_on_the_twin_is_its_small_signal_gain():
    from flexmpc.plant import FlexurePrinterTwin, small_signal_gain_N_per_V
    from flexmpc.plant.spec import resolve_plant
    from flexmpc.tuning.pid_tuner import plant_static_gain

    params = resolve_plant("calibrated")
    np.testing.assert_array_equal(plant_static_gain(FlexurePrinterTwin(params, seed=3)),
                                  small_signal_gain_N_per_V(params))
