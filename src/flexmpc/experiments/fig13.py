"""Fig. 13: pressure-film maps of the standard and the adaptive NN-MPC, and the difference of
the mean pressure between the inner and the outer half of the width.

The twin's pressure across the width (8 strips over the 88.9 mm contact) is recorded along the
printed length during the Fig. 12 runs (12 N, 1 mm/s); the film (Prescale LLLW) reads
0.05-0.2 MPa, so the maps are drawn in that range.  As the paper divides its films, the inner
portion is the half of the width nearer the inner flexure.

On the nominal twin the model is accurate and both controllers balance the ends; the paper's
machine differed from its model.  So the same print is also run on the twin with the model
mismatch of Fig. 8 (``config.fig8_plant``: stiffer flexure, softer stamp), with disturbances.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from flexmpc.experiments import fig12
from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import controller_available
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import twin_caption
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed

__all__ = ["KEY", "tasks", "assemble", "run", "portion_pressures"]

KEY = "fig13"


def portion_pressures(pressure: dict[str, Any], skip_s: float) -> dict[str, Any]:
    """Mean and standard deviation of the pressure of the inner and outer half of the width.

    Parameters
    ----------
    pressure : dict
        The ``pressure`` record of a closed-loop run (``time_s``, ``pressure_MPa`` (n, strips),
        ``strip_positions_mm``).
    skip_s : float
        Start-up left out, s.

    Returns
    -------
    dict
        ``inner_mean_MPa``, ``outer_mean_MPa``, ``inner_std_MPa``, ``outer_std_MPa``,
        ``difference_MPa`` (outer minus inner), ``abs_difference_MPa``.
    """
    t = np.asarray(pressure["time_s"], dtype=float)
    p = np.asarray(pressure["pressure_MPa"], dtype=float)[t >= skip_s]
    x = np.asarray(pressure["strip_positions_mm"], dtype=float)
    centre = 0.5 * (x[0] + x[-1])
    inner, outer = p[:, x < centre], p[:, x > centre]
    d = float(outer.mean() - inner.mean())
    return {
        "inner_mean_MPa": float(inner.mean()), "outer_mean_MPa": float(outer.mean()),
        "inner_std_MPa": float(inner.std()), "outer_std_MPa": float(outer.std()),
        "difference_MPa": d, "abs_difference_MPa": abs(d),
    }


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """The Fig. 12 runs (same keys: run once when both are asked for), and the same print on
    the mismatched plant."""
    ref = {"kind": "constant", "level_N": fig12.LEVEL_N, "duration_s": config.fig12_duration_s}
    mismatch = [
        Task(f"fig13/mismatch/{ctrl}", closed_loop,
             {"controller": ctrl, "model": context.spec, "reference": ref,
              "seed": task_seed(config.seed, "fig12"), "skip_s": config.skip_s,
              "plant": config.plant(config.fig8_plant),
              "pressure_every_steps": config.pressure_every_steps},
             cost_s=config.fig12_duration_s * 0.3)
        for ctrl in fig12.CONTROLLERS if controller_available(ctrl)
    ]
    return fig12.tasks(config, context) + mismatch


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """Maps and inner/outer pressure difference per controller, beside the paper's."""
    conditions: dict[str, Any] = {}
    for cond, prefix in (("nominal", "fig12"), ("mismatch", "fig13/mismatch")):
        maps: dict[str, Any] = {}
        for ctrl in fig12.CONTROLLERS:
            key = f"{prefix}/{ctrl}"
            if not controller_available(ctrl):
                maps[ctrl] = {"status": "unavailable",
                              "reason": f"controller {ctrl!r} is not registered"}
                continue
            v = outcome_value(outcomes, key)
            if v is None or "pressure" not in v:
                maps[ctrl] = {"status": "error",
                              "reason": task_error(outcomes.get(key)) or "no pressure"}
                continue
            pr = v["pressure"]
            maps[ctrl] = {**portion_pressures(pr, config.skip_s), "map": pr,
                          "rmse_N": v.get("rmse_N"),
                          "steady_state_error_N": v.get("steady_state_error_N")}
        conditions[cond] = maps
    # the record of a nominal and a mismatched twin, laid out as Table V's (alike in shape)
    return {
        "caption": twin_caption("Pressure across the width along the printed length",
                                config.plant_variant, "12 N, 1 mm/s"),
        "film_range_MPa": [0.05, 0.2],
        "skip_s": config.skip_s,
        "maps": conditions["nominal"],
        "mismatch": {"plant": config.plant(config.fig8_plant), "maps": conditions["mismatch"]},
        "paper": paper_values()["fig13"],
    }


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Fig. 13 on its own."""
    return run_module(sys.modules[__name__], config, context, runner)
