"""Every command's ``--help`` shows its source: each option's help, each paragraph and each
example line as written (no markup eaten, no example line broken), for every command of the app.
"""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys

import pytest
import typer
import typer.rich_utils
from typer.testing import CliRunner

from flexmpc.cli import app
from flexmpc.cli._help import MAX_EXAMPLE_CHARS, example_lines, is_block, paragraphs

#: Every command, as the app has them (not a list written here).
COMMANDS = {info.name: info for info in app.registered_commands}
#: Terminal escape sequences (where a CI forces colour) and rich's box-drawing characters.
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
BOX = re.compile("[\u2500-\u257f]")


def _norm(text: str) -> str:
    return " ".join(BOX.sub(" ", text).split())


def _source(name: str):
    """The click command of ``name`` as typer builds it by default: its help as declared."""
    info = copy.copy(COMMANDS[name])
    info.cls = None
    return typer.main.get_command_from_info(info, pretty_exceptions_short=True,
                                            rich_markup_mode="rich")


def _render(args: list[str], columns: int, monkeypatch) -> str:
    monkeypatch.setattr(typer.rich_utils, "MAX_WIDTH", None)  # $TERMINAL_WIDTH aside
    res = CliRunner().invoke(app, [*args, "--help"], env={"COLUMNS": str(columns)})
    assert res.exit_code == 0, res.output
    return ANSI.sub("", res.output)


def _prose(help_text: str) -> list[str]:
    return [p for p in paragraphs(help_text) if not is_block(p)]


def test_the_commands_are_those_of_the_app():
    group = typer.main.get_command(app)
    assert sorted(group.commands) == sorted(COMMANDS)
    assert len(COMMANDS) >= 14


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_shows_every_option_help_and_paragraph_as_written(name, monkeypatch):
    out = _norm(_render([name], 1000, monkeypatch))
    source = _source(name)
    for param in source.params:
        if param.help:
            assert _norm(param.help) in out, f"{name} {param.opts[0]}: {param.help!r}"
    for par in _prose(source.help):
        assert _norm(par) in out, f"{name}: {par!r}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_example_lines_render_whole_at_80_columns(name, monkeypatch):
    lines = example_lines(COMMANDS[name].help)
    assert lines, f"{name} --help has no example"
    rendered = [line.rstrip() for line in _render([name], 80, monkeypatch).splitlines()]
    for line in lines:
        assert len(line) <= MAX_EXAMPLE_CHARS, f"{name}: {line!r} is longer than a terminal"
        indent = len(line) - len(line.lstrip())
        assert any(r.strip() == line.strip() and r.startswith(" " * indent) for r in rendered), (
            f"{name}: example line {line!r} not shown whole:\n" + "\n".join(rendered))
        if line.endswith("\\"):  # a command goes on over lines: a shell joins them when pasted
            assert line.endswith(" \\")


def test_top_level_help_shows_each_command_and_its_first_paragraph(monkeypatch):
    out = _norm(_render([], 1000, monkeypatch))
    assert _norm(app.info.help) in out
    for name, info in COMMANDS.items():
        assert f" {name} " in out
        assert _norm(paragraphs(info.help)[0]) in out, name


def test_help_shows_the_bracketed_words(monkeypatch):
    assert "pip install 'flexmpc[onnx]'" in _norm(_render(["export-onnx"], 1000, monkeypatch))
    assert "its [controller] table" in _norm(_render(["export-c"], 1000, monkeypatch))
    for name in ("identify", "simulate", "compare", "serve-twin", "hmi", "export-c", "run"):
        assert "a TOML [plant] file" in _norm(_render([name], 1000, monkeypatch)), name


def test_identify_help_names_the_compared_models_and_the_data_columns():
    from flexmpc.ident.comparison import TABLE1_MODELS
    from flexmpc.ident.dataset import COLUMNS

    helps = {p.name: p.help for p in _source("identify").params}
    for model in TABLE1_MODELS:
        assert ("multi-step NN" if model == "nn_multi_step" else model.upper()) in helps["compare"]
    for column in COLUMNS:
        assert column in helps["data"]


def test_hmi_plant_is_the_plant_option_of_the_other_commands(monkeypatch, capsys):
    """``hmi --plant`` takes a variant or a TOML file: the option and the loader of the others."""
    import flexmpc.cli._common as common
    import flexmpc.runtime.session as session
    from flexmpc.cli import main

    plants = {name: next(p for p in _source(name).params if p.name == "plant").help
              for name in ("hmi", "simulate", "identify", "compare", "serve-twin")}
    assert len(set(plants.values())) == 1, plants

    seen = []
    load = common.load_plant_params
    monkeypatch.setattr(common, "load_plant_params", lambda p: seen.append(p) or load(p))

    class Stop(Exception):
        pass

    def no_run(*args, **kwargs):
        raise Stop

    monkeypatch.setattr(session, "run_session", no_run)
    with pytest.raises(Stop):
        main(["hmi", "--twin", "--plant", "calibrated", "--controller", "pid", "--port", "0"])
    assert [str(p) for p in seen] == ["calibrated"]
    assert main(["hmi", "--twin", "--plant", "nosuch", "--controller", "pid"]) == 2
    assert "neither a plant variant" in capsys.readouterr().err


_PLAIN = """
import json, sys
from typer.testing import CliRunner
from flexmpc.cli import app
out = {c.name: CliRunner().invoke(app, [c.name, "--help"], env={"COLUMNS": "80"}).output
       for c in app.registered_commands}
json.dump(out, sys.stdout)
"""


def test_help_without_rich_shows_examples_whole_and_no_escapes():
    """Typer's plain formatter (``TYPER_USE_RICH=0``) keeps the example blocks too."""
    proc = subprocess.run([sys.executable, "-c", _PLAIN], capture_output=True, text=True,
                          check=True, env={**__import__("os").environ, "TYPER_USE_RICH": "0"})
    outputs = json.loads(proc.stdout)
    assert sorted(outputs) == sorted(COMMANDS)
    for name, out in outputs.items():
        assert "\\[" not in out, name
        flat = "".join(out.split())
        for param in _source(name).params:  # the plain formatter also breaks at hyphens
            if param.help:
                assert "".join(param.help.split()) in flat, f"{name} {param.opts[0]}"
        rendered = [line.strip() for line in out.splitlines()]
        for line in example_lines(COMMANDS[name].help):
            assert line.strip() in rendered, f"{name}: {line!r}"
