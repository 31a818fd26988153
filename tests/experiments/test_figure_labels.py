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


@pytest.mark.parametrize("variant", ["fast", "calibrated"])
def test_every_figure_names_the_twin_its_section_ran_on(monkeypatch, tmp_path, variant):
    """The reproduction records each section's twin (``label_twin``); every figure's title
    or panel titles name it, so a calibrated-twin figure can never be taken for a default one."""
    import matplotlib.figure

    from flexmpc.experiments.base import label_twin
    from flexmpc.experiments.config import quick_config
    from flexmpc.report import writer
    from tests.experiments.test_report import synthetic_results

    results = synthetic_results()
    results["table3"] = {"controller": "adaptive", "step_N": [12.0, 14.0], "rows": [
        {"lambda": 0.1, "trace": {"time_s": [0.0, 0.01], "y_N": [[12, 12], [13, 13]],
                                  "reference_N": [[12, 12], [14, 14]],
                                  "true_force_N": [[12, 12], [13, 13]]}}]}
    results["table7"] = {}
    config = quick_config(plant_variant=variant)
    for key, section in results.items():
        label_twin(section, key, config)
    texts: dict[str, str] = {}
    real_savefig = matplotlib.figure.Figure.savefig

    def capture(fig, *args, **kwargs):
        parts = [fig._suptitle.get_text() if fig._suptitle else ""]
        parts += [ax.get_title() for ax in fig.axes]
        texts[str(len(texts))] = " | ".join(parts)
        return real_savefig(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", capture)
    for name, (key, plot, extra) in writer.FIGURES.items():
        before = len(texts)
        if plot(results[key], tmp_path / name, *extra) is None:
            continue
        text = texts[str(before)]
        words = results[key]["twin"]
        assert words in text, (name, words, text)
        other = "calibrated" if variant == "fast" else "default"
        assert other not in text, (name, text)
