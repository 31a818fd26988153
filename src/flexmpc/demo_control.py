"""The controller part of ``flexmpc demo``: Table IV on the twin and a Figs. 9-11-like figure."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from flexmpc._io import atomic_open, write_json
from flexmpc.ident import NarxConfig, identify_on_plant
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.report.tracking import plot_tracking
from flexmpc.sim.compare import compare_controllers, format_table4

__all__ = ["run_control_comparison"]


def run_control_comparison(
    out: Path,
    *,
    model: Any = None,
    quick: bool = False,
    seed: int = 0,
    echo: Callable[[str], None] = print,
) -> dict:
    """Compare every controller on step, ramp and sine; write ``table4.md``, ``table4.json``
    and ``tracking.png`` under ``out``; return the summary entry.

    Parameters
    ----------
    out : Path
        Output directory.
    model : NarxNet, optional
        The identified model; without one, the paper's identification is run on the twin
        (``quick``: 8000 samples, one LM restart; else 50,000 samples, three restarts).
    quick : bool
    seed : int
        Seed of the identification (when run here) and of every twin.
    echo : callable
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if model is None:
        n = 8000 if quick else 50_000
        res = identify_on_plant(FlexurePrinterTwin(seed=seed), n_samples=n, seed=seed,
                                config=NarxConfig(restarts=1 if quick else 3, seed=seed))
        model = res.model
        echo(f"identified the NARX model on {n} samples: one-step test RMSE "
             f"{res.metrics['one_step_rmse_N']['mean']:.4f} N")
    comp = compare_controllers(model, seed=seed)
    table = format_table4(comp.table4)
    with atomic_open(out / "table4.md", "w", encoding="utf-8") as fh:
        fh.write("Table IV on the twin: RMSE of the measured force, mean of the two ends\n\n")
        fh.write(table + "\n")
    write_json(out / "table4.json", comp.to_json())
    png = plot_tracking(comp.results, out / "tracking.png")
    echo(table)
    echo(f"controller comparison -> table4.md, table4.json, {png.name}")
    return {
        "table4": _story_rows(comp),
        "table": (out / "table4.md").name,
        "figure": png.name,
    }


#: The metrics of each run the demo's summary keeps beside Table IV's RMSE (those its verdict
#: weighs: :func:`flexmpc.report.story.table4_story`).
STORY_METRICS = ("rmse_true_force_N", "overshoot_true_force_pct", "steady_state_error_N")


def _story_rows(comp: Any) -> dict:
    """Table IV's RMSE per controller and reference, with :data:`STORY_METRICS` of each run."""
    return {name: {ref: {**entry, **{k: comp.details[name][ref].get(k) for k in STORY_METRICS}}
                   for ref, entry in row.items()}
            for name, row in comp.table4.items()}
