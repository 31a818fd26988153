"""Table IV and Figs. 9-11: every controller on the step, ramp and sine references, both ends.

On the default twin (runout, web-tension ripple, drift, load-cell noise and quantisation), as
the paper's experiments.  RMSE is on the measured force (as in the paper) and, beside it, on the
twin's true contact force, with the true force's per-step overshoot and the line-width deviation
it prints.  Each cell runs on ``config.table4_seeds`` twin seeds, the same for every controller
(:func:`seeds`), and reports the mean and spread over them
(:func:`flexmpc.sim.seed_cells.seed_cell`); the verdict compares the runs seed by seed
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
from flexmpc.control.specs import MARGIN_ROW
from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import (
    baseline_settings,
    mpc_settings,
    pid_gains_document,
)
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import twin_caption
from flexmpc.experiments.reference_specs import make_reference_from_spec, reference_specs
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed
from flexmpc.sim.compare import Table4Plan, Table4Row
from flexmpc.tuning.pid_tuner import portable_command

__all__ = ["KEY", "tasks", "assemble", "run", "TRACED", "MARGIN_ROW", "rows", "seeds", "plan"]

KEY = "table4"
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


def plan(config: ReproduceConfig) -> Table4Plan:
    """The reproduction's Table IV (:class:`~flexmpc.sim.compare.Table4Plan`): :func:`rows`,
    the references of ``config`` (:func:`~flexmpc.experiments.reference_specs.reference_specs`,
    recorded from their start), :func:`seeds` of each, :data:`TRACED` traced."""
    refs = {name: make_reference_from_spec(spec) for name, spec in reference_specs(config).items()}
    return Table4Plan(
        rows=tuple(Table4Row(label, ctrl, settings)
                   for label, (ctrl, settings) in rows(config).items()),
        references=refs, seeds={name: tuple(seeds(config, name)) for name in refs},
        settle_s=0.0, traced=TRACED)


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """One task per run of :func:`plan` (row, reference and seed); the first seed's run of a
    row of :data:`TRACED` keeps its trace."""
    return [Task(run.key, closed_loop,
                 {"controller": run.row.controller, "model": context.spec,
                  "reference": run.reference.to_spec(), "seed": run.seed,
                  "settings": None if run.row.settings is None else dict(run.row.settings),
                  "plant": config.plant(), "trace_every_steps": 2 if run.trace else 0},
                 cost_s=3.0)
            for run in plan(config).runs()]


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """Per controller and reference, the cell over the seeds (every figure of a run: RMSE of
    both ends and their mean, of the true force, its per-step overshoot, the line-width
    deviation, ...; mean, ``spread`` and ``per_seed``; the reference, the length of its record
    and the settling before it), beside the paper's; a cell with a failed seed is an error
    naming it (:meth:`~flexmpc.sim.compare.Table4Plan.assemble`)."""
    table, traces = plan(config).assemble(
        lambda run: outcome_value(outcomes, run.key),
        lambda run: task_error(outcomes.get(run.key)))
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
        "paper": paper_values()["table4"],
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
