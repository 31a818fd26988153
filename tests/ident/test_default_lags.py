"""identify's default lag order: the record's loop delay plus one, at least the paper's 2
(docs/identification.md, "The lag order")."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.conftest import examples

from flexmpc.cli import main
from flexmpc.ident.identify import PAPER_LAGS, default_lags
from flexmpc.ident.model_io import read_narx

QUICK = ["--samples", "2500", "--restarts", "1", "--max-iter", "5", "--no-progress"]


@given(st.one_of(st.none(), st.integers(1, 100)))
@settings(max_examples=examples(50), deadline=None)
def test_the_default_never_leaves_the_acting_command_out(delay):
    lags = default_lags(delay)
    assert lags >= PAPER_LAGS
    if delay is not None:
        assert lags == max(PAPER_LAGS, delay + 1) and lags > delay


@pytest.mark.parametrize(("plant", "given", "want", "rule"), [
    ("calibrated", None, 3, "the loop delay + 1"),
    ("fast", None, 2, "the loop delay + 1"),
    ("calibrated", 2, 2, "given"),
])
def test_identify_fits_the_lags_of_its_loop(tmp_path, capsys, plant, given, want, rule):
    out, js = tmp_path / "m.npz", tmp_path / "m.json"
    args = ["identify", "--plant", plant, "--out", str(out), "--json", str(js), *QUICK]
    if given is not None:
        args += ["--lags", str(given)]
    assert main(args) == 0
    choice = json.loads(js.read_text())["lag_choice"]
    assert choice["lags"] == want and choice["rule"].startswith(rule)
    cfg = read_narx(out).config
    assert cfg.n_u == cfg.n_y == want
    assert f"lags: {want} (" in capsys.readouterr().out


def test_a_forced_order_below_the_delay_is_refused_by_name(tmp_path, capsys):
    assert main(["identify", "--plant", "calibrated", "--lags", "1",
                 "--out", str(tmp_path / "m.npz"), *QUICK]) == 2
    err = capsys.readouterr().err
    assert "--lags (n_u) 1 is shorter than the record's loop delay of 2" in err
