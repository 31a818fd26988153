"""The one Table IV runner (flexmpc.sim.compare): its plan's runs, the cells it assembles and
the reference lengths they record, the same for compare, demo and reproduce."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.errors import InputError
from flexmpc.sim import RampReference, StepReference
from flexmpc.sim.compare import (
    Table4Plan,
    Table4Row,
    compare_controllers,
    format_table4,
    reference_record,
)
from tests.conftest import examples

REFS = {"step": StepReference(levels_N=(12.0, 13.0), hold_s=0.5),
        "ramp": RampReference(low_N=11.0, high_N=12.0, hold_s=0.2, ramp_s=0.5)}


@settings(max_examples=examples(40), deadline=None)
@given(n_rows=st.integers(1, 4), n_seeds=st.integers(1, 4), traced=st.integers(0, 4),
       unknown=st.booleans())
def test_runs_are_every_row_reference_and_seed_once(n_rows, n_seeds, traced, unknown):
    rows = tuple(Table4Row(f"row{i}", ("pid", "pid-ff", "nnmpc", "adaptive")[i]) for i in
                 range(n_rows)) + ((Table4Row("ghost", "no-such-controller"),) if unknown else ())
    seeds = {name: tuple(range(10 * k, 10 * k + n_seeds)) for k, name in enumerate(REFS)}
    plan = Table4Plan(rows, REFS, seeds, traced=tuple(f"row{i}" for i in range(traced)))
    runs = plan.runs()
    assert len(runs) == n_rows * len(REFS) * n_seeds
    assert len({r.key for r in runs}) == len(runs)
    assert all(r.row.label != "ghost" for r in runs)
    assert {(r.row.label, r.reference_name, r.seed) for r in runs} == {
        (row.label, name, s) for row in rows[:n_rows] for name in REFS for s in seeds[name]}
    assert all(r.trace == (r.seed_index == 0 and int(r.row.label[3:]) < traced) for r in runs)

    def value(run):
        out = {"rmse_N": [run.seed, 2.0 * run.seed], "rmse_mean_N": 1.5 * run.seed}
        return {**out, "trace": {"time_s": [0.0]}} if run.trace else out

    table, traces = plan.assemble(value, lambda run: "unused")
    if unknown:
        assert table["ghost"]["status"] == "unavailable"
        assert "no-such-controller" in table["ghost"]["reason"]
    for row in rows[:n_rows]:
        for name, ref in REFS.items():
            cell = table[row.label][name]
            assert cell["seeds"] == list(seeds[name]) and cell["n_seeds"] == n_seeds
            assert cell["rmse_mean_N"] == pytest.approx(1.5 * np.mean(seeds[name]))
            assert cell["duration_s"] == ref.duration_s and cell["settle_s"] == 0.0
            assert cell["reference"] == ref.to_spec()
            assert "trace" not in cell
    assert set(traces) == {f"row{i}" for i in range(min(traced, n_rows))}


def test_a_failed_seed_makes_its_cell_an_error_naming_the_run():
    plan = Table4Plan((Table4Row("pid", "pid"),), REFS, {n: (1, 2) for n in REFS})
    table, _ = plan.assemble(lambda run: None if run.seed == 2 else {"rmse_mean_N": 0.1},
                             lambda run: f"boom {run.seed}")
    for name in REFS:
        assert table["pid"][name] == {"status": "error",
                                      "reason": f"table4/pid/{name}/seed1: boom 2"}


@pytest.mark.parametrize("kw, param", [
    ({"rows": ()}, "rows"),
    ({"references": {}}, "references"),
    ({"seeds": {"step": (0,)}}, "seeds"),
    ({"settle_s": -1.0}, "settle_s"),
    ({"settle_s": float("nan")}, "settle_s"),
])
def test_a_bad_plan_is_refused_naming_the_argument(kw, param):
    args = {"rows": (Table4Row("pid", "pid"),), "references": REFS,
            "seeds": {n: (0,) for n in REFS}, **kw}
    with pytest.raises(InputError) as err:
        Table4Plan(**args)
    assert err.value.param == param


def test_compare_refuses_an_unknown_controller():
    with pytest.raises(InputError, match="'nope' is not one of"):
        compare_controllers(None, controllers=("nope",), references=("ramp",))


def test_compare_cells_record_the_reference_and_the_length_they_ran():
    comp = compare_controllers(None, controllers=("pid",), references=("step", "ramp"), seed=3,
                               settle_s=0.5)
    for ref in ("step", "ramp"):
        cell = comp.table4["pid"][ref]
        res = comp.results["pid"][ref]
        period_s = float(np.median(np.diff(res.time_s)))
        # the record is as long as the cell says, after the settling it says
        assert cell["duration_s"] == pytest.approx(res.time_s.size * period_s, abs=period_s)
        assert cell["settle_s"] == 0.5 and cell["seeds"] == [3]
        assert cell["reference"]["kind"] == ref
        assert cell["rmse_mean_N"] == pytest.approx(np.mean(cell["rmse_N"]))
        assert comp.details["pid"][ref]["duration_s"] == cell["duration_s"]
    assert f"step ({comp.table4['pid']['step']['duration_s']:g} s)" in format_table4(comp.table4)


def test_reproduce_runs_the_same_plan_it_assembles():
    from types import SimpleNamespace

    from flexmpc.experiments import table4
    from flexmpc.experiments.config import quick_config

    config = quick_config(table4_controllers=("pid", "adaptive"), table4_seeds=2)
    plan = table4.plan(config)
    tasks = table4.tasks(config, SimpleNamespace(spec="the model"))
    assert [t.key for t in tasks] == [r.key for r in plan.runs()]
    assert [r.row.label for r in plan.runs()][-1] == table4.MARGIN_ROW
    for task, run in zip(tasks, plan.runs(), strict=True):
        assert task.kwargs["seed"] == run.seed
        assert task.kwargs["reference"] == run.reference.to_spec()
        assert task.kwargs["model"] == "the model"
    # the reproduction records its references from their start, at the config's lengths
    assert reference_record("step", plan.references["step"], 0.0)["duration_s"] == (
        len(config.step_levels_N) * config.step_hold_s)
    assert reference_record("sine", plan.references["sine"], 0.0)["duration_s"] == (
        config.sine_duration_s)
    assert plan.settle_s == 0.0
