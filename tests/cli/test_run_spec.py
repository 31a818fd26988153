"""One spec for a run: `flexmpc run` and `flexmpc hmi` take their defaults from RunSpec, and
RunSpec's supervisor defaults are the supervisor's."""

from __future__ import annotations

import dataclasses
import inspect

import pytest
import typer.main

from flexmpc.cli import app
from flexmpc.cli.run_spec import RUN_DEFAULTS, RunSpec
from flexmpc.runtime.session import run_session
from flexmpc.runtime.supervisor import SupervisorConfig

#: run's option parameters whose RunSpec field has another name (units in the field's name).
_RENAMED = {"u_v": "u_V", "level_n": "level_N", "retract_v": "retract_V",
            "max_rmse_n": "max_rmse_N", "max_rate": "max_rate_V_per_s",
            "handover_n": "handover_N", "setpoint_range_n": "setpoint_range_N"}


def _command(name: str):
    cmd = typer.main.get_command(app).commands[name]
    return {p.name: p.default for p in cmd.params}


def test_every_option_of_run_defaults_to_the_spec():
    defaults = _command("run")
    fields = {f.name for f in dataclasses.fields(RunSpec)}
    checked = 0
    for opt, value in defaults.items():
        field = _RENAMED.get(opt, opt)
        if field not in fields or field == "machine":
            continue
        want = getattr(RUN_DEFAULTS, field)
        got = tuple(value) if isinstance(value, list) else value
        assert got == (tuple(want) if isinstance(want, list) else want), opt
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize("opt,field", [("fallback", "fallback"), ("seed", "seed"),
                                       ("reference", "reference"), ("level_n", "level_N")])
def test_the_hmi_shares_runs_defaults(opt, field):
    assert _command("hmi")[opt] == getattr(RUN_DEFAULTS, field)


def test_the_specs_supervisor_and_session_defaults_are_theirs():
    sup = SupervisorConfig()
    assert RUN_DEFAULTS.hold_s == sup.hold_s
    assert RUN_DEFAULTS.max_rate_V_per_s == sup.max_rate_V_per_s
    assert RUN_DEFAULTS.retract_V == tuple(sup.retract_V)
    assert RUN_DEFAULTS.settle_s == inspect.signature(run_session).parameters["settle_s"].default


def test_a_spec_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        RUN_DEFAULTS.seed = 3  # type: ignore[misc]
