"""The controller comparison of the paper's Table IV: every controller on step, ramp and sine."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexmpc._paper import TABLE4_REFERENCES
from flexmpc.control.registry import TABLE4_CONTROLLERS, make_controller
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.sim.closed_loop import SimResult, simulate_closed_loop
from flexmpc.sim.metrics import summary
from flexmpc.sim.references import make_reference

__all__ = ["TABLE4_REFERENCES", "DEFAULT_SETTLE_S", "Comparison", "compare_controllers",
           "format_table4"]

#: Closed-loop settling on the reference's first value before each record, s.
DEFAULT_SETTLE_S = 1.0


@dataclass(frozen=True)
class Comparison:
    """Outcome of :func:`compare_controllers`.

    Attributes
    ----------
    table4 : dict
        ``{controller: {reference: {"rmse_N": [inner, outer], "rmse_mean_N": x}}}``.
    details : dict
        ``{controller: {reference: metrics summary}}`` (:func:`flexmpc.sim.metrics.summary`).
    results : dict
        ``{controller: {reference: SimResult}}``.
    """

    table4: dict
    details: dict
    results: dict[str, dict[str, SimResult]]

    def to_json(self) -> dict:
        """``{"table4": ..., "details": ...}``."""
        return {"table4": self.table4, "details": self.details}


def compare_controllers(
    model: Any,
    *,
    params: PlantParams | None = None,
    controllers: Sequence[str] = TABLE4_CONTROLLERS,
    references: Sequence[str] = TABLE4_REFERENCES,
    seed: int = 0,
    settle_s: float = DEFAULT_SETTLE_S,
    configs: dict[str, dict] | None = None,
    on_run: Callable[[str, str, dict], None] | None = None,
) -> Comparison:
    """Run each controller on each reference against a fresh twin (same seed for all).

    Parameters
    ----------
    model : NarxNet
        The identified model the MPCs use.
    params : PlantParams, optional
        The twin (default: nominal).
    controllers, references : sequence of str
        Names (:data:`~flexmpc.control.registry.CONTROLLER_NAMES`, reference names or CSVs).
    seed : int
        Seed of every twin.
    settle_s : float
        See :func:`~flexmpc.sim.simulate_closed_loop`.
    configs : dict, optional
        Per-controller setting overrides.
    on_run : callable, optional
        ``on_run(controller, reference, summary)`` after each run (progress reporting).
    """
    params = params or PlantParams()
    configs = configs or {}
    table4: dict = {}
    details: dict = {}
    results: dict = {}
    for name in controllers:
        table4[name], details[name], results[name] = {}, {}, {}
        for ref_name in references:
            twin = FlexurePrinterTwin(params, seed=seed)
            ctrl = make_controller(name, model=model, config=configs.get(name),
                                   input_limits_V=twin.input_limits_V,
                                   control_period_s=twin.control_period_s)
            res = simulate_closed_loop(twin, ctrl, make_reference(ref_name), seed=seed,
                                       settle_s=settle_s)
            summ = summary(res)
            table4[name][ref_name] = {"rmse_N": summ["rmse_N"],
                                      "rmse_mean_N": summ["rmse_mean_N"]}
            details[name][ref_name] = summ
            results[name][ref_name] = res
            if on_run is not None:
                on_run(name, ref_name, summ)
    return Comparison(table4, details, results)


def format_table4(table4: dict) -> str:
    """Table IV as Markdown: mean RMSE of the two ends, N, per controller and reference."""
    refs = list(next(iter(table4.values())).keys()) if table4 else []
    lines = ["| controller | " + " | ".join(refs) + " |",
             "|---|" + "---|" * len(refs)]
    for name, row in table4.items():
        vals = []
        for r in refs:
            v = row[r]["rmse_mean_N"]
            vals.append("diverged" if v is None or not np.isfinite(v) else f"{v:.4f} N")
        lines.append(f"| {name} | " + " | ".join(vals) + " |")
    return "\n".join(lines)
