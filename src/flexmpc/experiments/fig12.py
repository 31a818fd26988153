"""Fig. 12: the contact force at both ends over one print-roller revolution at 12 N, 1 mm/s.

The adaptive NN-MPC (and the standard one, for contrast) hold 12 N on the default twin for
``config.fig12_duration_s`` (full: one revolution, 2 pi 27 mm / 1 mm/s = 169.6 s).  The same
runs record the pressure across the width for Fig. 13.
"""

from __future__ import annotations

import sys
from typing import Any

from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig, one_revolution_s
from flexmpc.experiments.controllers import controller_available
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import twin_caption
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed

__all__ = ["KEY", "tasks", "assemble", "run", "CONTROLLERS", "LEVEL_N", "BOUND_N"]

KEY = "fig12"
CONTROLLERS = ("adaptive", "nnmpc")
LEVEL_N = 12.0
#: The paper's bound on the RMSE of each end, N.
BOUND_N = 0.075


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """One long constant-force run per controller, with the pressure recorded (shared with
    Fig. 13)."""
    ref = {"kind": "constant", "level_N": LEVEL_N, "duration_s": config.fig12_duration_s}
    return [
        Task(f"fig12/{ctrl}", closed_loop,
             {"controller": ctrl, "model": context.spec, "reference": ref,
              "seed": task_seed(config.seed, "fig12"), "skip_s": config.skip_s,
              "plant": config.plant(), "trace_every_steps": 10, "pressure_every_steps": config.pressure_every_steps},
             cost_s=config.fig12_duration_s * 0.3)
        for ctrl in CONTROLLERS if controller_available(ctrl)
    ]


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """RMSE per end of each controller against the paper's 0.075 N, and the force traces."""
    runs: dict[str, Any] = {}
    for ctrl in CONTROLLERS:
        key = f"fig12/{ctrl}"
        if not controller_available(ctrl):
            runs[ctrl] = {"status": "unavailable", "reason": f"controller {ctrl!r} is not registered"}
            continue
        v = outcome_value(outcomes, key)
        if v is None:
            runs[ctrl] = {"status": "error", "reason": task_error(outcomes.get(key))}
            continue
        v = {k: val for k, val in v.items() if k != "pressure"}
        if v.get("rmse_N") and v["rmse_N"][0] is not None:
            v["within_bound"] = bool(max(v["rmse_N"]) <= BOUND_N)
        runs[ctrl] = v
    return {
        "caption": twin_caption("Contact force over one print-roller revolution at 12 N and "
                                "1 mm/s", config.plant_variant),
        "level_N": LEVEL_N,
        "duration_s": config.fig12_duration_s,
        "one_revolution_s": one_revolution_s(1.0),
        "skip_s": config.skip_s,
        "bound_N": BOUND_N,
        "runs": runs,
        "paper": paper_values()["fig12"],
    }


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Fig. 12 on its own."""
    return run_module(sys.modules[__name__], config, context, runner)
