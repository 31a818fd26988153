"""Table IV and Figs. 9-11: every controller on the step, ramp and sine references, both ends.

On the default twin (runout, web-tension ripple, drift, load-cell noise and quantisation), as
the paper's experiments.  RMSE is on the measured force (as in the paper) and, beside it, on the
twin's true contact force, with the true force's per-step overshoot and the line-width deviation
it prints.  Each cell runs on ``config.table4_seeds`` twin seeds, the same for every controller
(:func:`seeds`), and reports the mean and spread over them
(:func:`flexmpc.experiments.seed_cells.seed_cell`); the verdict compares the runs seed by seed
(:func:`flexmpc.sim.paired.paired_verdict`).

The paper's proposed controller is ``adaptive`` on the paper's cost (4) (lambda = 0.1, no late
scenario: :func:`flexmpc.control.registry.paper_cost_overrides`), as in Tables II and III: the
verdict judges it against the baselines, none of which keeps a delay margin either. The
shipped default, which also plans for one period more loop delay, is the row
:data:`MARGIN_ROW` beside it (``docs/control.md``, "Delay margin").
"""

from __future__ import annotations

import sys
from typing import Any

from flexmpc.control import registry
from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import (
    baseline_settings,
    controller_available,
    mpc_settings,
    pid_gains_document,
)
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import twin_caption
from flexmpc.experiments.reference_specs import reference_specs
from flexmpc.experiments.seed_cells import seed_cell
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed
from flexmpc.tuning.pid_tuner import portable_command

__all__ = ["KEY", "tasks", "assemble", "run", "TRACED", "MARGIN_ROW", "rows", "seeds"]

KEY = "table4"
#: The row of the shipped ``adaptive`` (its defaults: the delay margin of one period).
MARGIN_ROW = "adaptive-margin"
#: Controllers whose traces are kept for Figs. 9-11 (the paper shows these two).
TRACED = ("adaptive", "nnmpc", "pid")


def rows(config: ReproduceConfig) -> dict[str, tuple[str, dict[str, Any] | None]]:
    """``{row: (controller, settings)}`` of the table: each of ``config.table4_controllers``
    (``adaptive`` on the paper's cost; the PIDs with ``config.pid_gains``), then, where
    ``adaptive`` is one of them, :data:`MARGIN_ROW` (``adaptive`` with its defaults)."""
    out: dict[str, tuple[str, dict[str, Any] | None]] = {}
    for ctrl in config.table4_controllers:
        settings = (mpc_settings(paper_cost_of=ctrl) if ctrl == "adaptive"
                    else baseline_settings(config, ctrl))
        out[ctrl] = (ctrl, settings)
    if "adaptive" in out:
        out[MARGIN_ROW] = ("adaptive", None)
    return out


def seeds(config: ReproduceConfig, reference: str) -> list[int]:
    """The twin seeds of ``reference``'s cells, ``config.table4_seeds`` of them: the same for
    every row, so that the rows compare seed by seed (the first is the one seed of earlier
    versions, ``task_seed(config.seed, "table4/<reference>")``)."""
    return [task_seed(config.seed, f"table4/{reference}" + (f"/{i}" if i else ""))
            for i in range(config.table4_seeds)]


def _key(row: str, reference: str, i: int) -> str:
    return f"table4/{row}/{reference}" + (f"/seed{i}" if i else "")


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """One task per row, reference and seed (:func:`seeds`); the first seed's run of a row of
    :data:`TRACED` keeps its trace."""
    out = []
    for row, (ctrl, settings) in rows(config).items():
        if not controller_available(ctrl):
            continue
        for name, spec in reference_specs(config).items():
            for i, seed in enumerate(seeds(config, name)):
                out.append(Task(
                    _key(row, name, i), closed_loop,
                    {"controller": ctrl, "model": context.spec, "reference": spec,
                     "seed": seed, "settings": settings, "plant": config.plant(),
                     "trace_every_steps": 2 if row in TRACED and i == 0 else 0},
                    cost_s=3.0,
                ))
    return out


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """Per controller and reference, the cell over the seeds (every figure of a run: RMSE of
    both ends and their mean, of the true force, its per-step overshoot, the line-width
    deviation, ...; mean, ``spread`` and ``per_seed``), beside the paper's; a cell with a
    failed seed is an error naming it."""
    refs = list(reference_specs(config))
    paper = paper_values()["table4"]
    table: dict[str, Any] = {}
    traces: dict[str, Any] = {}
    for label, (ctrl, _) in rows(config).items():
        if not controller_available(ctrl):
            table[label] = {"status": "unavailable",
                            "reason": f"controller {ctrl!r} is not registered"}
            continue
        row: dict[str, Any] = {}
        for name in refs:
            keys = [_key(label, name, i) for i in range(config.table4_seeds)]
            runs = [outcome_value(outcomes, key) for key in keys]
            failed = [key for key, v in zip(keys, runs, strict=True) if v is None]
            if failed:
                row[name] = {"status": "error", "reason": "; ".join(
                    f"{key}: {task_error(outcomes.get(key))}" for key in failed)}
                continue
            trace = runs[0].pop("trace", None)
            if trace is not None:
                traces.setdefault(label, {})[name] = trace
            row[name] = seed_cell(runs, seeds(config, name))
        table[label] = row
    return {
        "caption": twin_caption("RMSE (N) of the measured force for each controller and "
                                "reference", config.plant_variant,
                                f"mean over {config.table4_seeds} twin seeds"),
        "n_seeds": config.table4_seeds,
        "margin_row": MARGIN_ROW if MARGIN_ROW in table else None,
        "margin_settings": dict(registry.DELAY_MARGIN),
        "references": reference_specs(config),
        "rmse": table,
        "traces": traces,
        "baselines": baselines_entry(config),
        "paper": paper,
    }


def baselines_entry(config: ReproduceConfig) -> dict[str, Any]:
    """The PID baselines' tuning: objective, command and gains (for the report)."""
    doc = pid_gains_document(config)
    return {"objective": doc.get("objective", {}).get("statement"),
            "command": portable_command(doc["command"]) if doc.get("command") else None,
            "plant": doc.get("plant"),
            "gains": {name: {"gains": e["gains"], "score_N": e.get("score_N")}
                      for name, e in doc["controllers"].items()}}


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Table IV on its own."""
    return run_module(sys.modules[__name__], config, context, runner)
