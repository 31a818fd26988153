"""One meaning per option name: an option shared by several commands is declared once
(cli/_options.py) and says the same in each command's help."""

from __future__ import annotations

from collections import defaultdict

import pytest
import typer.main

from flexmpc.cli import app

#: Options whose meaning is the same wherever they appear (``--controller`` and ``--model``
#: mean one thing too, but each command says which controllers it takes and where a model
#: comes from by default).
SHARED = ("--seed", "--plant", "--settle-s", "--level-N", "--reference", "--retract-V", "--u-V")


def _helps() -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = defaultdict(dict)
    for name, cmd in typer.main.get_command(app).commands.items():
        for p in cmd.params:
            for opt in p.opts:
                out[opt][name] = p.help or ""
    return out


@pytest.mark.parametrize("option", SHARED)
def test_a_shared_option_says_one_thing(option):
    helps = _helps()[option]
    assert len(helps) >= 2, f"{option} is not shared"
    assert len(set(helps.values())) == 1, helps


def test_seed_and_plant_are_on_every_command_that_draws_or_simulates():
    helps = _helps()
    for cmd in ("simulate", "identify", "compare", "reproduce", "demo", "bench", "run",
                "serve-twin", "hmi"):
        assert cmd in helps["--seed"], cmd
    for cmd in ("simulate", "identify", "compare", "reproduce", "run", "serve-twin", "hmi",
                "export-c", "tune-pid"):
        assert cmd in helps["--plant"], cmd
