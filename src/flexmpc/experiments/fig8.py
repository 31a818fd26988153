"""Fig. 8: the update laws under a model mismatch: none, weights and biases, biases only.

The simulation twin with a stiffer flexure and a softer stamp than the model was identified on
(``config.fig8_plant``) holds a constant 12 N at both ends under ``nnmpc`` (no update),
``full-update`` (every weight and bias updated online, the paper's reference [18]),
``adaptive-paper`` (Algorithm 1, output bias with gain 1) and ``adaptive`` (the shipped update:
an input offset, gain 0.3). Each law's entry records the update of the controller that ran it
(``update``: disturbance model, gain, online rate), from which the report draws its labels.

Each law is judged by the instability criterion of Table II
(:func:`flexmpc.experiments.table2.instability_reasons`).
"""

from __future__ import annotations

import sys
from typing import Any

from flexmpc.control.registry import default_config
from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import controller_available
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import SIMULATION_PLANT, twin_caption
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed
from flexmpc.experiments.table2 import instability_reasons

__all__ = ["KEY", "tasks", "assemble", "run", "LAWS", "update_of", "update_label",
           "LAW_LETTERS"]

KEY = "fig8"

#: Update law -> controller.
LAWS = {
    "none": "nnmpc",
    "weights_and_biases": "full-update",
    "biases_only_paper": "adaptive-paper",
    "biases_only": "adaptive",
}
LEVEL_N = 12.0
#: The panel letters of the paper's Fig. 8 (c' is the shipped update, not in the paper).
LAW_LETTERS = {"none": "(a)", "weights_and_biases": "(b)", "biases_only_paper": "(c)",
               "biases_only": "(c')"}


def update_of(controller: str) -> dict[str, Any]:
    """The online update of the registered ``controller``: what the Fig. 8 labels say."""
    cfg = default_config(controller)
    update = {"disturbance_model": cfg.disturbance_model, "bias_gain": float(cfg.bias_gain),
              "online_rate": float(cfg.online_rate)}
    return {**update, "label": update_label(update)}


def update_label(update: dict[str, Any]) -> str:
    """Words for an update (``update_of``), e.g. ``"input offset, gain 0.3"``."""
    if update.get("online_rate", 0.0) > 0.0:
        return f"weights and biases, rate {update['online_rate']:g}"
    if update.get("bias_gain", 0.0) == 0.0:
        return "no update"
    where = "input offset" if update.get("disturbance_model") == "input" else "output bias"
    return f"{where}, gain {update['bias_gain']:g}"


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """One task per update law (the same plant seed for all)."""
    plant = config.plant({**SIMULATION_PLANT, **config.fig8_plant})
    ref = {"kind": "constant", "level_N": LEVEL_N, "duration_s": config.fig8_duration_s}
    return [
        Task(f"fig8/{law}", closed_loop,
             {"controller": ctrl, "model": context.spec, "reference": ref,
              "seed": task_seed(config.seed, "fig8"), "plant": plant, "skip_s": config.skip_s,
              "trace_every_steps": 2},
             cost_s=config.fig8_duration_s * 0.2)
        for law, ctrl in LAWS.items() if controller_available(ctrl)
    ]


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """Per law: RMSE and steady-state error per end, and the trace."""
    laws: dict[str, Any] = {}
    for law, ctrl in LAWS.items():
        key = f"fig8/{law}"
        if not controller_available(ctrl):
            laws[law] = {"controller": ctrl, "status": "unavailable",
                         "reason": f"controller {ctrl!r} is not registered"}
            continue
        v = outcome_value(outcomes, key)
        if v is None:
            laws[law] = {"controller": ctrl, "status": "error",
                         "reason": task_error(outcomes.get(key))}
        else:
            reasons = instability_reasons(v)
            laws[law] = {"controller": ctrl, **v, "stable": not reasons, "unstable_reasons": reasons,
                         "update": update_of(ctrl), "panel": LAW_LETTERS.get(law, "")}
    return {
        "caption": twin_caption("Update laws under a model mismatch, constant 12 N",
                                config.plant_variant, simulation=True),
        "plant": config.plant({**SIMULATION_PLANT, **config.fig8_plant}),
        "level_N": LEVEL_N,
        "laws": laws,
        "paper": paper_values()["fig8"],
    }


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Fig. 8 on its own."""
    return run_module(sys.modules[__name__], config, context, runner)
