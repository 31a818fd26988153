"""Each figure's labels come from the configuration that produced it."""

from __future__ import annotations

import pytest

from flexmpc.control.registry import default_config
from flexmpc.experiments import fig8
from flexmpc.report.plots import fig8_titles


@pytest.mark.parametrize("law", list(fig8.LAWS))
def test_fig8_title_names_the_update_the_controller_runs(law):
    ctrl = fig8.LAWS[law]
    cfg = default_config(ctrl)
    results = {"laws": {law: {"controller": ctrl, "update": fig8.update_of(ctrl),
                              "panel": fig8.LAW_LETTERS[law]}}}
    title = fig8_titles(results)[law]
    assert ctrl in title
    if cfg.online_rate > 0:
        assert f"rate {cfg.online_rate:g}" in title
    elif cfg.bias_gain == 0:
        assert "no update" in title
    else:
        assert f"gain {cfg.bias_gain:g}" in title
        where = "input offset" if cfg.disturbance_model == "input" else "output bias"
        assert where in title


def test_shipped_adaptive_is_labelled_as_an_input_offset_with_its_gain():
    title = fig8_titles({"laws": {"biases_only": {
        "controller": "adaptive", "update": fig8.update_of("adaptive"), "panel": "(c')"}}})
    cfg = default_config("adaptive")
    assert title["biases_only"] == (f"(c') input offset, gain {cfg.bias_gain:g} (adaptive)")
