"""docs/symbols.md names only what exists, with the defaults the code has.

The page's tables (header ``| paper | meaning | paper's value | flexmpc | default |``) are read
as they are written: every name in the flexmpc column is resolved (an option of a command, a
field of a settings class, a parameter of a function, an entry of a module's table), and the
default column's value is compared with the default of the row's first name.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import math
import re
from pathlib import Path

import pytest
import typer

from flexmpc.cli import app

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "symbols.md"
HEADER = ["paper", "meaning", "paper's value", "flexmpc", "default"]
CODE = re.compile(r"`([^`]+)`")
COMMAND = re.compile(r"^flexmpc ([a-z][a-z-]*)$")
OPTION = re.compile(r"^flexmpc ([a-z][a-z-]*) (--[A-Za-z][\w-]*)$")
FIELD = re.compile(r"^([A-Z]\w*)\.(\w+)$")
CALL = re.compile(r"^(flexmpc(?:\.\w+)+)\((\w+)\)$")
ENTRY = re.compile(r'^(flexmpc(?:\.\w+)+)\["(\w+)"\]$')


def _settings_classes():
    """The settings classes the page may name, each with the instance whose defaults count."""
    from flexmpc.control.nnmpc import NNMPCConfig
    from flexmpc.control.pid import PIDConfig
    from flexmpc.control.registry import default_config
    from flexmpc.experiments.config import ReproduceConfig
    from flexmpc.ident import NarxConfig
    from flexmpc.plant import PlantParams
    from flexmpc.runtime.engagement import EngagementConfig
    from flexmpc.runtime.loop_delay import LoopDelayWindow
    from flexmpc.runtime.supervisor import SupervisorConfig

    return {
        "NNMPCConfig": (NNMPCConfig, default_config("adaptive")),
        "PIDConfig": (PIDConfig, default_config("pid")),
        "NarxConfig": (NarxConfig, NarxConfig()),
        "PlantParams": (PlantParams, PlantParams()),
        "SupervisorConfig": (SupervisorConfig, SupervisorConfig()),
        "LoopDelayWindow": (LoopDelayWindow, LoopDelayWindow()),
        "EngagementConfig": (EngagementConfig, EngagementConfig()),
        "ReproduceConfig": (ReproduceConfig, ReproduceConfig()),
    }


def _rows(text: str) -> list[dict[str, str]]:
    rows, header = [], None
    for line in text.splitlines():
        if not line.startswith("|"):
            header = None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
            continue
        if set(line) <= set("|-: "):
            continue
        if header == HEADER:
            assert len(cells) == len(HEADER), line
            rows.append(dict(zip(HEADER, cells, strict=True)))
    return rows


ROWS = _rows(PAGE.read_text(encoding="utf-8"))
COMMANDS = typer.main.get_command(app).commands


def _option(command: str, flag: str):
    assert command in COMMANDS, f"no command {command!r}"
    for param in COMMANDS[command].params:
        if flag in param.opts or flag in getattr(param, "secondary_opts", ()):
            return param
    raise AssertionError(f"flexmpc {command} has no option {flag}")


def resolve(name: str):
    """The default of one name of the flexmpc column (``None`` for a command, a file or
    prose); a name that does not exist, or a token that looks like a name of no known form,
    fails."""
    if m := OPTION.match(name):
        return _option(*m.groups()).default
    if m := COMMAND.match(name):
        assert m[1] in COMMANDS, f"no command {m[1]!r}"
        return None
    if m := FIELD.match(name):
        classes = _settings_classes()
        assert m[1] in classes, f"{name}: {m[1]} is not a settings class the page may name"
        cls, instance = classes[m[1]]
        fields = {f.name for f in dataclasses.fields(cls)}
        assert m[2] in fields, f"{cls.__name__} has no field {m[2]!r}"
        return getattr(instance, m[2])
    if m := CALL.match(name):
        module, func = m[1].rsplit(".", 1)
        sig = inspect.signature(getattr(importlib.import_module(module), func))
        assert m[2] in sig.parameters, f"{m[1]} has no parameter {m[2]!r}"
        return sig.parameters[m[2]].default
    if m := ENTRY.match(name):
        module, table = m[1].rsplit(".", 1)
        return getattr(importlib.import_module(module), table)[m[2]]
    if name.startswith(("src/", "docs/")):
        assert (ROOT / name).is_file(), f"no file {name}"
        return None
    assert not name.startswith(("flexmpc", "--")), (
        f"{name!r} looks like a name but is none the page may use: write "
        "`flexmpc COMMAND --option`, `Class.field`, `flexmpc.module.func(param)` or "
        '`flexmpc.module.TABLE["key"]`')
    return None


def _is_name(token: str) -> bool:
    return bool(token.startswith(("src/", "docs/")) or OPTION.match(token) or COMMAND.match(token) or FIELD.match(token) or CALL.match(token)
                or ENTRY.match(token))


def _same(a, b) -> bool:
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return a is b or a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0)
    return a == b


def test_the_page_has_its_tables():
    assert len(ROWS) >= 40
    named = " ".join(r["flexmpc"] for r in ROWS)
    for must in ("NNMPCConfig.prediction_horizon_steps", "NNMPCConfig.control_horizon_steps",
                 "NNMPCConfig.move_weight", "NNMPCConfig.learning_rate", "NNMPCConfig.bias_gain",
                 "NNMPCConfig.late_weight", "flexmpc identify --hidden", "flexmpc identify --lags",
                 "PlantParams.control_period_s", "NNMPCConfig.input_limits_V",
                 "flexmpc run --max-rate-V-per-s"):
        assert f"`{must}`" in named, must


@pytest.mark.parametrize("row", ROWS, ids=[r["paper"][:40] for r in ROWS])
def test_every_name_exists_and_every_default_is_the_codes(row):
    tokens = CODE.findall(row["flexmpc"])
    names = [t for t in tokens  # the names with a default of their own
             if OPTION.match(t) or FIELD.match(t) or CALL.match(t) or ENTRY.match(t)]
    for token in tokens:
        resolve(token)  # every name resolves; a name-like token that is none fails
    default = row["default"]
    if default == "—":
        return
    assert names, f"{row['paper']}: a default without a name it belongs to"
    m = re.fullmatch(r"`([^`]+)`", default)
    assert m, f"{row['paper']}: the default cell must be one literal in backticks, got {default!r}"
    stated = ast.literal_eval(m[1])
    actual = resolve(names[0])
    assert _same(stated, actual), f"{names[0]}: the page says {stated!r}, the code has {actual!r}"


def test_a_wrong_name_fails():
    """The checks can fail: a misspelt option, field, class or parameter is refused."""
    for bad in ("flexmpc identify --lag", "NNMPCConfig.move_weights", "NNMPConfig.move_weight",
                "flexmpc.ident.excitation.pulse_train(pulse_len)", "--lags",
                "flexmpc nosuch --x", "flexmpc nosuch", "src/flexmpc/data/nosuch.json",
                "flexmpc/data/pid_gains.json"):
        with pytest.raises((AssertionError, AttributeError, ImportError)):
            resolve(bad)
    assert not _same(0.3, 0.1) and not _same((6.0, 20.0), (6.0, 21.0)) and not _same(None, 0)
