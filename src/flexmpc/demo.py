"""The end-to-end demo behind ``flexmpc demo``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from flexmpc._io import write_json
from flexmpc._json import jsonable
from flexmpc._paper import TABLE4_REFERENCES, paper_values
from flexmpc.demo_control import run_control_comparison
from flexmpc.ident import NarxConfig, identify_on_plant
from flexmpc.ident.excitation import pulse_train
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.report.figures import plot_pulse_train
from flexmpc.report.figures_ident import plot_identification
from flexmpc.report.story import plain, table4_story
from flexmpc.report.writer import render_report

__all__ = ["run_demo"]


def run_demo(
    out: Path, *, quick: bool = False, seed: int = 0, echo: Callable[[str], None] = print
) -> dict:
    """Run the demo, write its PNGs, ``summary.json`` and the report under ``out``; return the
    summary.

    The summary and the report open with the verdict (:func:`verdict`); what is printed names
    the files written relative to ``out``, and ends with the verdict.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    twin = FlexurePrinterTwin(seed=seed)
    n = 1500 if quick else 3000
    u = pulse_train(n, period_s=twin.control_period_s, seed=seed)
    y0 = twin.reset(seed=seed, u0_V=u[0])
    y = np.empty_like(u)
    for k in range(n):
        y[k] = y0 if k == 0 else twin.step(u[k - 1])
    t = np.arange(n) * twin.control_period_s
    png = plot_pulse_train(t, u, y, out / "pulse_train.png")
    summary = {
        "pulse_train": {
            "samples": n,
            "force_min_N": y.min(axis=0).tolist(),
            "force_max_N": y.max(axis=0).tolist(),
            "figure": png.name,
        }
    }
    echo(f"pulse train: {n} samples, forces {y.min():.2f}..{y.max():.2f} N -> {png.name}")
    summary["identification"], model = _identify(out, quick=quick, seed=seed, echo=echo)
    # the controllers against each other (Table IV, Figs. 9-11) on the identified model

    summary["control"] = run_control_comparison(
        out, model=model, quick=quick, seed=seed, echo=echo
    )
    summary = {"verdict": verdict(summary), **summary}
    write_json(out / "summary.json", summary)
    report = _write_report(out, summary)
    echo(f"report -> {report['report.md'].name}, {report['report.html'].name}, summary.json "
         f"(in {out})")
    echo("")
    for paragraph in summary["verdict"]:
        echo(plain(paragraph))
        echo("")
    return summary


def verdict(summary: dict) -> list[str]:
    """The demo's verdict in words, from its results: the identification beside the paper's
    one-step RMSE, then the controllers (:func:`flexmpc.report.story.table4_story`).

    Parameters
    ----------
    summary : dict
        The demo's summary with its ``identification`` and ``control`` entries.

    Returns
    -------
    list of str
        Paragraphs of Markdown.
    """
    paper = paper_values()
    ident = summary["identification"]
    ours = ident["one_step_rmse_N"]["mean"]
    theirs = next((r["rmse_N"] for r in paper["table1"]["rows"] if r["model"] == "NN"), None)
    line = (f"**Identification.** One-step test RMSE of the NARX network {ours:.4f} N on "
            f"{ident['samples']:,} samples of the twin")
    if theirs is not None:
        word = "below" if ours < theirs else "above" if ours > theirs else "equal to"
        line += f", {word} the paper's {theirs:g} N on its machine"
    multi = ident.get("multi_step_rmse_N") or {}
    if multi.get("mean") is not None:
        line += (f"; over {multi.get('horizon_steps')} steps, the MPC's horizon, "
                 f"{multi['mean']:.4f} N")
    return [line + ".", *table4_story(summary["control"]["table4"], paper["table4"]["rmse_N"])]


def _write_report(out: Path, summary: dict) -> dict[str, Path]:
    """``report.md`` and a self-contained ``report.html`` of the demo's results."""
    ident = summary["identification"]
    table4 = summary["control"]["table4"]
    paper = paper_values()["table4"]["rmse_N"]
    refs = TABLE4_REFERENCES
    blocks = [
        ("h1", "flexmpc demo: the adaptive NN-MPC on the digital twin"),
        ("h2", "Verdict"),
        *[("p", paragraph) for paragraph in summary["verdict"]],
        ("h2", "What ran"),
        ("p", "Pulse-train excitation of the twin (paper Figs. 5-6), identification of the NARX "
              "network by Levenberg-Marquardt (Section III-B, Fig. 7), and every controller on "
              "the step, ramp and sine references (Table IV, Figs. 9-11). `flexmpc reproduce` "
              "gives every table and figure of the paper."),
        ("h2", "Excitation"),
        ("img", summary["pulse_train"]["figure"], "pulse-train inputs and load-cell responses"),
        ("h2", "Identification"),
        ("table", ["metric", "inner (N)", "outer (N)", "mean (N)"], [
            [name, *(f"{v:.4f}" for v in ident[key]["per_output"]), f"{ident[key]['mean']:.4f}"]
            for name, key in (("one-step test RMSE", "one_step_rmse_N"),
                              (f"{ident['multi_step_rmse_N']['horizon_steps']}-step RMSE",
                               "multi_step_rmse_N"),
                              ("free-run RMSE", "free_run_rmse_N"))
        ]),
        ("p", f"{ident['samples']} samples (80 % training, 20 % test), fit in "
              f"{ident['fit_time_s']:.1f} s."),
        ("img", ident["figure"], "test data and one-step predictions (cf. Fig. 7)"),
        ("h2", "Controllers (Table IV)"),
        ("p", "RMSE of the measured force, mean of the two ends, N; the paper's Table IV "
              "beside it (its experiments on the machine; '—': not in the paper)."),
        ("table", ["controller", *refs, *(f"paper {r}" for r in refs)], [
            [f"`{name}`", *(f"{table4[name][r]['rmse_mean_N']:.4f}" for r in refs),
             *(f"{paper[name][r]:.4f}" if name in paper else "—" for r in refs)]
            for name in table4
        ]),
        ("img", summary["control"]["figure"], "adaptive against standard NN-MPC (cf. Figs. 9-11)"),
    ]
    images = {b[1]: out / b[1] for b in blocks if b[0] == "img"}
    return render_report(blocks, images, out)


def _identify(
    out: Path, *, quick: bool, seed: int, echo: Callable[[str], None]
) -> tuple[dict, object]:
    """Identification on the twin over the default working space (6-20 N, splits up to 4 N;
    ``quick``: 8000 samples, one LM restart; else
    50,000 samples, three restarts); writes ``model.npz`` and ``fig7_identification.png``."""
    n = 8000 if quick else 50_000
    config = NarxConfig(seed=seed, restarts=1 if quick else 3)
    res = identify_on_plant(FlexurePrinterTwin(seed=seed), n_samples=n, seed=seed, config=config)
    model_path = res.model.save(out / "model.npz")
    test = res.test
    png = plot_identification(
        test.time_s, test.y, res.model.predict(test.u, test.y), out / "fig7_identification.png",
        lag=res.model.max_lag, window_s=20.0,
        title="NARX one-step prediction on the test split (cf. paper Fig. 7)",
    )
    m = res.metrics
    echo(
        f"identification: {n} samples, one-step test RMSE {m['one_step_rmse_N']['mean']:.4f} N, "
        f"{m['multi_step_rmse_N']['horizon_steps']}-step {m['multi_step_rmse_N']['mean']:.4f} N, "
        f"free run {m['free_run_rmse_N']['mean']:.4f} N, fit {m['fit_time_s']:.1f} s -> {png.name}"
    )
    entry = {"samples": n, **jsonable(m), "model": model_path.name, "figure": png.name}
    return entry, res.model
