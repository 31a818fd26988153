"""The measured times of the long commands: one table, shown by each command's help and by
docs/performance.md; every run it lists is a command line the command accepts."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from flexmpc.cli import app
from flexmpc.cli._times import TIMES, about, markdown_table, time_help

PERFORMANCE = Path(__file__).resolve().parents[2] / "docs" / "performance.md"
#: The commands that take more than 10 s at their defaults (measured: see TIMES).
LONG_COMMANDS = ("demo", "identify", "reproduce", "tune-pid", "bench", "compare")
COMMANDS = typer.main.get_command(app).commands


def _norm(text: str) -> str:
    return " ".join(re.sub("[\u2500-\u257f]", " ", text).split())


def test_every_long_command_has_a_time_at_its_defaults():
    for name in LONG_COMMANDS:
        labels = [m.label for m in TIMES[name]]
        assert "at the defaults" in labels, name
    assert set(TIMES) <= set(COMMANDS)


@pytest.mark.parametrize("name", sorted(TIMES))
def test_the_help_states_the_time(name, monkeypatch):
    import typer.rich_utils

    monkeypatch.setattr(typer.rich_utils, "MAX_WIDTH", None)
    res = CliRunner().invoke(app, [name, "--help"], env={"COLUMNS": "1000"})
    assert res.exit_code == 0, res.output
    out = _norm(re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", res.output))
    assert _norm(time_help(name)) in out
    for m in TIMES[name]:
        assert f"{about(m.wall_s)} {m.label}" in out


@pytest.mark.parametrize("name", sorted(TIMES))
def test_each_measured_run_is_a_command_line_of_the_command(name):
    params = COMMANDS[name].params
    opts = {o for p in params for o in (*p.opts, *getattr(p, "secondary_opts", ()))}
    for m in TIMES[name]:
        words = m.command.split()
        assert words[:2] == ["flexmpc", name], m.command
        flags = [w for w in words if w.startswith("--")]
        assert set(flags) <= opts, (m.command, set(flags) - opts)
        required = {p.opts[0] for p in params if p.required}
        assert required <= set(flags), (m.command, required - set(flags))
        assert m.wall_s > 0 and len(m.load) == 2 and min(m.load) >= 0
        assert (m.label == "at the defaults") == (
            not set(flags) - {"--out", "--json", "--model"}), m


def test_docs_performance_shows_the_table():
    import subprocess
    import sys

    assert markdown_table() in PERFORMANCE.read_text(encoding="utf-8")
    script = PERFORMANCE.parents[1] / "scripts" / "command_times.py"
    res = subprocess.run([sys.executable, str(script), "--check"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize(("seconds", "text"), [
    (3, "about 10 s"), (48.8, "about 50 s"), (62.9, "about 60 s"), (93, "about 2 min"),
    (182, "about 3 min"), (599, "about 10 min"), (640, "about 10 min"), (1750, "about 30 min"),
    (3600, "about 1 h"), (5500, "about 1.5 h"),
])
def test_about_rounds_generously(seconds, text):
    assert about(seconds) == text


def test_about_refuses_a_time_that_is_not_one():
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            about(bad)
