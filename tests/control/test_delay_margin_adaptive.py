"""``adaptive`` keeps a delay margin of one period (the late scenario of its cost), where the
paper's cost (4) alone rings: the requirement of every default controller."""

from __future__ import annotations

import pytest

from flexmpc.control.registry import paper_cost_overrides
from flexmpc.experiments.working_space import PLANTS
from flexmpc.plant import PlantParams
from flexmpc.tuning.delay_margin import check_delay, registry_factory, twin_factory

REFERENCES = ("step", "ramp", "sine", "constant")


def _checks(model, params, config=None):
    make_plant = twin_factory(params)
    make_ctrl = registry_factory("adaptive", model=model, config=config)
    nominal = check_delay(make_ctrl, make_plant, 0, references=REFERENCES)
    late = check_delay(make_ctrl, make_plant, 1, references=REFERENCES,
                       nominal_rmse_N={r: c.rmse_mean_N for r, c in nominal.items()})
    return nominal, late


@pytest.mark.parametrize("machine", ["nominal", "flexure +20 %", "stiff + soft stamp"])
def test_adaptive_stands_one_period_more_on_the_highest_gain_machines(model, machine):
    nominal, late = _checks(model, PlantParams.from_mapping(dict(PLANTS[machine])))
    for ref, c in late.items():
        assert c.finite and c.settles, (ref, c)
        assert c.rmse_ratio <= 2.0, (ref, c)
    assert late["step"].worst_settling_time_s <= 1.0
    # at the design delay it still tracks at the noise floor off the steps
    for ref in ("ramp", "sine", "constant"):
        assert nominal[ref].rmse_mean_N < 0.04, (ref, nominal[ref])


def test_the_papers_cost_alone_rings_one_period_late(model):
    """The mechanism the late scenario removes: the near-deadbeat plan of cost (4) with
    lambda = 0.1 on the nominal twin, one period late, rings (RMSE more than 2x on every
    reference)."""
    _, late = _checks(model, PlantParams(), paper_cost_overrides("adaptive"))
    assert all(c.rmse_ratio > 2.0 for c in late.values()), late
