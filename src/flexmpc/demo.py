"""The end-to-end demo behind ``flexmpc demo``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from flexmpc._io import write_json
from flexmpc.ident.excitation import pulse_train
from flexmpc.plant import FlexurePrinterTwin

__all__ = ["run_demo"]


def run_demo(
    out: Path, *, quick: bool = False, seed: int = 0, echo: Callable[[str], None] = print
) -> dict:
    """Run the demo, write its PNGs and ``summary.json`` under ``out``; return the summary."""
    from flexmpc.report.figures import plot_pulse_train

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
    echo(f"pulse train: {n} samples, forces {y.min():.2f}..{y.max():.2f} N -> {png}")
    summary["identification"], model = _identify(out, quick=quick, seed=seed, echo=echo)
    # the controllers against each other (Table IV, Figs. 9-11) on the identified model
    from flexmpc.demo_control import run_control_comparison

    summary["control"] = run_control_comparison(
        out, model=model, quick=quick, seed=seed, echo=echo
    )
    write_json(out / "summary.json", summary)
    return summary


def _identify(
    out: Path, *, quick: bool, seed: int, echo: Callable[[str], None]
) -> tuple[dict, object]:
    """The paper's identification on the twin (``quick``: 8000 samples, one LM restart; else
    50,000 samples, three restarts); writes ``model.npz`` and ``fig7_identification.png``."""
    from flexmpc.ident import NarxConfig, identify_on_plant
    from flexmpc.ident.model_io import to_jsonable
    from flexmpc.report.figures_ident import plot_identification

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
        f"free run {m['free_run_rmse_N']['mean']:.4f} N, fit {m['fit_time_s']:.1f} s -> {png}"
    )
    entry = {"samples": n, **to_jsonable(m), "model": model_path.name, "figure": png.name}
    return entry, res.model
