"""The delay margin (flexmpc.tuning.delay_margin) and the PID tuner under the delay
requirement."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from flexmpc.control.pid import PIDController
from flexmpc.control.registry import default_config
from flexmpc.errors import InputError
from flexmpc.plant import PlantParams
from flexmpc.tuning.delay_margin import (
    MarginCriteria,
    check_delay,
    delay_margin,
    loop_delay_periods,
    registry_factory,
    twin_factory,
)
from flexmpc.tuning.pid_tuner import TuningObjective, gains_document, tune_pid_gains
from tests.tuning.test_pid_tuner import LagPlant

REFERENCES = ("step", "ramp", "sine", "constant")


class DelayedLag(LagPlant):
    """:class:`LagPlant` behind ``extra`` more periods of command delay."""

    def __init__(self, seed: int = 0, extra: int = 0) -> None:
        self.extra = extra
        super().__init__(seed=seed)

    def reset(self, *, seed=None):
        self.queue = [self.initial_command_V.copy() for _ in range(self.extra)]
        return super().reset(seed=seed)

    def step(self, u):
        if self.queue:
            self.queue.append(np.asarray(u, dtype=float))
            u = self.queue.pop(0)
        return super().step(u)


def test_the_twins_loop_delay_and_the_extra_periods():
    assert loop_delay_periods(PlantParams()) == 1
    make = twin_factory(PlantParams(command_delay_periods=1))
    assert make.design_loop_delay_periods == 2
    assert make(0, 2).params.command_delay_periods == 3


def test_a_high_gain_pid_has_no_margin():
    # the tuning for the design delay alone (kp 0.025 V/N, ki 13.5 V/(N s)): fine at the
    # design delay, a limit cycle two periods later
    hot = replace(default_config("pid"), kp_V_per_N=(0.025, 0.025), ki_V_per_N_s=(13.5, 13.5),
                  kd_V_s_per_N=(0.0, 0.0))
    res = delay_margin(lambda plant: PIDController(hot), PlantParams(),
                       references=("step", "constant"), max_extra_periods=2, duration_s=6.0)
    assert res.design_passes and all(c.passes for c in res.checks[0].values())
    assert res.checks[0]["constant"].rmse_mean_N < 0.05
    assert res.margin_periods < 2 and not res.capped
    assert not res.passes(2)
    bad = res.checks[2]
    assert bad["constant"].rmse_ratio > 2.0 and not bad["constant"].passes
    assert not bad["step"].settles
    doc = json.loads(json.dumps(res.to_dict()))
    assert doc["margin_periods"] == res.margin_periods
    assert doc["extra_delay"]["+2"]["passes"] is False
    assert "RMSE" in doc["criteria"]["statement"]


def test_the_margin_counts_contiguous_passes_and_stops_at_the_first_failure():
    # a slow integral controller on the lag plant stands a long delay, a fast one does not
    def make_plant(seed, extra):
        return DelayedLag(seed, extra)

    def pid(ki):
        cfg = replace(default_config("pid"), kp_V_per_N=(0.0, 0.0), ki_V_per_N_s=(ki, ki),
                      kd_V_s_per_N=(0.0, 0.0), input_limits_V=((0.0, 7.0), (-3.0, 4.0)))
        return lambda plant: PIDController(cfg)

    slow = delay_margin(pid(2.0), make_plant, references=("constant",), max_extra_periods=3,
                        duration_s=3.0)
    assert slow.margin_periods == 3 and slow.capped and slow.design_loop_delay_periods is None
    assert slow.design_passes
    fast = delay_margin(pid(30.0), make_plant, references=("constant",), max_extra_periods=3,
                        duration_s=3.0, stop_at_failure=True)
    assert fast.margin_periods < 3 and not fast.capped
    assert sorted(fast.checks) == list(range(fast.margin_periods + 2))  # stopped after the failure


def test_a_loop_unstable_at_its_design_delay_has_no_margin():
    # a limit cycle at the design delay is no reference for the ratio: the margin is 0
    hot = replace(default_config("pid"), kp_V_per_N=(0.025, 0.025), ki_V_per_N_s=(40.0, 40.0),
                  kd_V_s_per_N=(0.0, 0.0))
    res = delay_margin(lambda plant: PIDController(hot), PlantParams(), references=("step",),
                       max_extra_periods=1, duration_s=6.0)
    assert not res.design_passes and res.margin_periods == 0 and not res.capped
    assert not res.checks[0]["step"].settles


def test_bad_margin_arguments_are_refused():
    with pytest.raises(InputError, match="max_extra_periods"):
        delay_margin(registry_factory("pid"), PlantParams(), max_extra_periods=0)
    with pytest.raises(InputError, match="nominal_rmse_N"):
        check_delay(registry_factory("pid"), twin_factory(PlantParams()), 1)
    with pytest.raises(InputError, match="max_rmse_ratio"):
        MarginCriteria(max_rmse_ratio=0.0)


def test_the_tuner_meets_the_requirement_where_the_free_tuning_does_not():
    obj = TuningObjective(references=("step",), seeds=(0,), duration_s=6.0)
    res = tune_pid_gains(lambda s: DelayedLag(s), objective=obj, controllers=("pid",),
                         max_evaluations=15, required_margin_periods=1,
                         make_delayed_plant=lambda s, e: DelayedLag(s, e))
    r = res["pid"]
    free = r.unconstrained
    assert free is not None and free.meets_requirement is False  # the requirement binds
    assert r.tuned_under_requirement and r.meets_requirement
    assert r.score_N >= free.score_N  # the price of the margin
    # checked again, independently of the tuner's own bookkeeping
    cfg = r.config
    nominal = check_delay(lambda plant: PIDController(cfg), lambda s, e: DelayedLag(s, e), 0,
                          references=obj.references, seeds=obj.seeds, duration_s=6.0)
    late = check_delay(lambda plant: PIDController(cfg), lambda s, e: DelayedLag(s, e), 1,
                       references=obj.references, seeds=obj.seeds, duration_s=6.0,
                       nominal_rmse_N={k: c.rmse_mean_N for k, c in nominal.items()})
    assert all(c.passes for c in late.values())
    doc = json.loads(json.dumps(gains_document(res, obj, plant="lag", command="test")))
    entry = doc["controllers"]["pid"]
    assert entry["delay_margin"]["meets_requirement"] is True
    assert entry["unconstrained"]["delay_margin"]["meets_requirement"] is False
    assert entry["unconstrained"]["gains"] != entry["gains"]
    assert doc["delay_requirement"]["tuned_under_it"] == ["pid"]


def test_a_requirement_needs_the_delayed_plant():
    with pytest.raises(InputError, match="make_delayed_plant"):
        tune_pid_gains(lambda s: LagPlant(seed=s), controllers=("pid",),
                       required_margin_periods=1)
def test_pid_on_the_nominal_twin_stands_one_period_more():
    # the shipped gains are tuned under the requirement: +1 period passes on every reference
    make_plant, make_ctrl = twin_factory(PlantParams()), registry_factory("pid")
    nominal = check_delay(make_ctrl, make_plant, 0, references=REFERENCES)
    late = check_delay(make_ctrl, make_plant, 1, references=REFERENCES,
                       nominal_rmse_N={r: c.rmse_mean_N for r, c in nominal.items()})
    for ref, c in late.items():
        assert c.passes, (ref, c)
        assert c.finite and c.settles and c.rmse_ratio <= 2.0
    assert late["step"].worst_settling_time_s <= 1.0


