"""Table V: printed line width at the inner and outer portion, from the twin's pressure.

The pressure-to-line-width model is Table V's fit (:mod:`flexmpc.experiments.line_width`,
documented in ``docs/reproduce.md``); within a portion the lines vary by ``sigma0`` for reasons
other than pressure, independent of it, so ``std(w) = sqrt(sigma0**2 + S**2 var(p))``.

The adaptive and the standard NN-MPC print the 88.9 mm pattern at 15 N and 1 mm/s on the default
twin, and again on the twin with the model mismatch of Fig. 8 (as Fig. 13); the pressure of
each strip along the printed length feeds the model.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import controller_available
from flexmpc.experiments.line_width import FORCE_N, line_width_model, nominal_pressure_MPa
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import twin_caption
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed

__all__ = [
    "KEY", "tasks", "assemble", "run", "line_width_model", "nominal_pressure_MPa", "CONTROLLERS",
]

KEY = "table5"
CONTROLLERS = ("adaptive", "nnmpc")


def line_width_stats(pressure: dict[str, Any], skip_s: float, model: dict[str, float],
                     p0_MPa: float) -> dict[str, Any]:
    """Mean and standard deviation of the modelled line width in the inner and outer half."""
    t = np.asarray(pressure["time_s"], dtype=float)
    p = np.asarray(pressure["pressure_MPa"], dtype=float)[t >= skip_s]
    x = np.asarray(pressure["strip_positions_mm"], dtype=float)
    centre = 0.5 * (x[0] + x[-1])
    s, w0, s0 = model["sensitivity_um_per_MPa"], model["w0_um"], model["sigma0_um"]
    out: dict[str, Any] = {}
    for name, mask in (("inner", x < centre), ("outer", x > centre)):
        pp = p[:, mask]
        out[name] = {
            "mean_um": float(w0 + s * (pp.mean() - p0_MPa)),
            "std_um": float(np.sqrt(s0**2 + (s * pp.std()) ** 2)),
            "mean_pressure_MPa": float(pp.mean()),
            "pressure_std_MPa": float(pp.std()),
        }
    out["difference_um"] = out["outer"]["mean_um"] - out["inner"]["mean_um"]
    return out


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """The nominal pressure, and one 15 N print per controller."""
    ref = {"kind": "constant", "level_N": FORCE_N, "duration_s": config.table5_duration_s}
    out = [Task("table5/p0", nominal_pressure_MPa, {"force_N": FORCE_N}, cost_s=0.5)]
    for cond, plant in (("nominal", config.plant()), ("mismatch", config.plant(config.fig8_plant))):
        out += [
            Task(f"table5/{cond}/{ctrl}", closed_loop,
                 {"controller": ctrl, "model": context.spec, "reference": ref,
                  "seed": task_seed(config.seed, "table5"), "skip_s": config.skip_s,
                  "plant": plant, "pressure_every_steps": config.pressure_every_steps},
                 cost_s=config.table5_duration_s * 0.3)
            for ctrl in CONTROLLERS if controller_available(ctrl)
        ]
    return out


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """Line-width statistics per controller beside the paper's Table V."""
    model = line_width_model()
    nominal = outcome_value(outcomes, "table5/p0")
    by_condition: dict[str, Any] = {}
    for cond in ("nominal", "mismatch"):
        rows: dict[str, Any] = {}
        for ctrl in CONTROLLERS:
            key = f"table5/{cond}/{ctrl}"
            if not controller_available(ctrl):
                rows[ctrl] = {"status": "unavailable",
                              "reason": f"controller {ctrl!r} is not registered"}
                continue
            v = outcome_value(outcomes, key)
            if v is None or nominal is None or "pressure" not in v:
                rows[ctrl] = {"status": "error",
                              "reason": task_error(outcomes.get(key)) or task_error(
                                  outcomes.get("table5/p0")) or "no pressure"}
                continue
            rows[ctrl] = {**line_width_stats(v["pressure"], config.skip_s, model,
                                             nominal["p0_MPa"]),
                          "rmse_N": v["rmse_N"], "steady_state_error_N": v.get("steady_state_error_N")}
        by_condition[cond] = rows
    # the record of a nominal and a mismatched twin, laid out as Fig. 13's (alike in shape)
    return {
        "caption": twin_caption("Modelled line width at the inner and outer portion",
                                config.plant_variant, "15 N, 1 mm/s"),
        "force_N": FORCE_N,
        "duration_s": config.table5_duration_s,
        "model": model,
        "nominal": nominal,
        "rows": by_condition["nominal"],
        "mismatch": {"plant": config.plant(config.fig8_plant), "rows": by_condition["mismatch"]},
        "paper": paper_values()["table5"],
    }


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Table V on its own."""
    return run_module(sys.modules[__name__], config, context, runner)
