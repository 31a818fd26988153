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
    write_json(out / "summary.json", summary)
    echo(f"pulse train: {n} samples, forces {y.min():.2f}..{y.max():.2f} N -> {png}")
    return summary
