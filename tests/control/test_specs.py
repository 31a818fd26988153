"""The controller specs are the one list of controllers: what each spec says holds of the
controller the registry builds, and every consumer (the CLI's help and checks, Table IV's rows,
the exports, the report's labels and colours) reads its names from them."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flexmpc.control import specs
from flexmpc.control.nnmpc import NNMPC
from flexmpc.control.pid import PIDController
from flexmpc.control.registry import _NNMPC_DEFAULTS, _PID_DEFAULTS, make_controller
from flexmpc.errors import InputError

SRC = Path(__file__).resolve().parents[2] / "src" / "flexmpc"
LIMITS_V = [[0.0, 7.0], [-3.0, 4.0]]


def test_every_registered_controller_has_one_spec_and_the_registry_nothing_else():
    assert set(specs.CONTROLLER_SPECS) == set(_NNMPC_DEFAULTS) | set(_PID_DEFAULTS) | {"constant"}
    for name, spec in specs.ROW_SPECS.items():
        assert spec.name == name
        assert re.fullmatch(r"#[0-9a-f]{6}", spec.colour), spec
        assert spec.exports <= {"c", "onnx"}
    # one colour and one label per row, so that figures and tables tell them apart
    assert len({s.colour for s in specs.ROW_SPECS.values()}) == len(specs.ROW_SPECS)
    assert len({s.label for s in specs.ROW_SPECS.values()}) == len(specs.ROW_SPECS)
    assert specs.ROW_SPECS[specs.MARGIN_ROW].family == "mpc"


def test_spec_family_and_model_need_are_what_the_registry_builds(small_ident):
    model = small_ident.model
    for name, spec in specs.CONTROLLER_SPECS.items():
        if spec.family == "open-loop":
            ctrl = make_controller(name, u_V=(4.0, 1.0))
            assert not spec.needs_model and not spec.is_pid
            continue
        if spec.needs_model:
            with pytest.raises(InputError, match="needs model"):
                make_controller(name, input_limits_V=LIMITS_V)
        ctrl = make_controller(name, model=model if spec.needs_model else None,
                               input_limits_V=LIMITS_V, control_period_s=0.01)
        assert isinstance(ctrl, NNMPC) == (spec.family == "mpc"), name
        assert isinstance(ctrl, PIDController) == spec.is_pid, name


def test_c_export_flag_is_what_the_c_generator_accepts(small_ident):
    from flexmpc.codegen.c_step import generate_c

    for name in specs.MODEL_CONTROLLERS:
        ctrl = make_controller(name, model=small_ident.model, input_limits_V=LIMITS_V)
        if name in specs.C_EXPORTABLE:
            code = generate_c(ctrl)
            assert "flexmpc_step.h" in code.source and "double" in code.header, name
        else:
            with pytest.raises(InputError, match="C export covers"):
                generate_c(ctrl)
    # the ONNX graph is the model: every controller with a model, and only those
    assert set(specs.ONNX_EXPORTABLE) == set(specs.MODEL_CONTROLLERS)


def test_unknown_name_is_refused_naming_the_argument_and_the_choices():
    with pytest.raises(InputError, match=r"'nope' is not one of pid, pid-ff") as err:
        specs.controller_spec("nope")
    assert err.value.param == "controller"
    assert specs.row_label("nope") == "nope" and specs.row_colour("nope") is None


def test_consumers_read_their_names_from_the_specs(tmp_path, capsys):
    from flexmpc.cli import app, main
    from flexmpc.cli._options import ControllerOpt
    from flexmpc.cli.compare import COMPARABLE
    from flexmpc.experiments.config import ReproduceConfig, quick_config
    from flexmpc.experiments.controllers import available_controllers
    from flexmpc.report import plots, writer

    assert ReproduceConfig().table4_controllers == specs.TABLE4_CONTROLLERS
    assert quick_config().table4_controllers == specs.TABLE4_CONTROLLERS
    assert available_controllers() == specs.CONTROLLER_NAMES
    assert set(COMPARABLE) == {n for n, s in specs.CONTROLLER_SPECS.items()
                               if s.family != "open-loop"}
    for name, spec in specs.ROW_SPECS.items():
        assert plots._label(name) == writer._label(name) == spec.label
    help_text = ControllerOpt.__metadata__[0].help
    assert all(name in help_text for name in specs.CONTROLLER_NAMES)

    runner = CliRunner()
    res = runner.invoke(app, ["export-c", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    words = " ".join(res.output.split())
    assert ", ".join(specs.C_EXPORTABLE) in words
    for name in set(specs.CONTROLLER_NAMES) - set(specs.C_EXPORTABLE):
        model = tmp_path / "m.npz"
        model.write_bytes(b"")
        assert main(["export-c", "--model", str(model), "--out", str(tmp_path / "c"),
                     "--controller", name]) == 2, name
        err = " ".join(capsys.readouterr().err.split())
        assert f"--controller {name!r}" in err
        assert "the C export covers " + ", ".join(specs.C_EXPORTABLE) in err


def _string_tuples(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)) and node.elts and all(
                isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts):
            yield node.lineno, frozenset(e.value for e in node.elts)


def test_no_module_writes_a_list_of_the_specs_again():
    """A literal that spells one of the specs' lists (all names, Table IV's, the model-based,
    the C-exportable) anywhere but in the specs is a second source of truth."""
    derived = {frozenset(v): k for k, v in {
        "CONTROLLER_NAMES": specs.CONTROLLER_NAMES,
        "TABLE4_CONTROLLERS": specs.TABLE4_CONTROLLERS,
        "MODEL_CONTROLLERS": specs.MODEL_CONTROLLERS,
        "C_EXPORTABLE": specs.C_EXPORTABLE,
        "ONNX_EXPORTABLE": specs.ONNX_EXPORTABLE,
    }.items()}
    found = []
    for path in SRC.rglob("*.py"):
        if path.name == "specs.py":
            continue
        for line, names in _string_tuples(ast.parse(path.read_text(encoding="utf-8"))):
            if names in derived:
                found.append(f"{path.relative_to(SRC)}:{line} spells {derived[names]}")
    assert not found, found
