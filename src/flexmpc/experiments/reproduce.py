"""The whole reproduction: identify once, run every experiment's tasks on one runner, assemble.

Phase 1 runs the simulations of every table and figure together (so the workers stay busy);
phase 2 the timing of Tables VI-VII alone, so that the step times are not measured beside other
simulations on the same cores.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from typing import Any

from flexmpc._json import jsonable
from flexmpc.experiments import (
    fig8,
    fig12,
    fig13,
    monte_carlo,
    table1,
    table2,
    table3,
    table4,
    table5,
    table6_7,
)
from flexmpc.experiments.base import Context, label_twin, prepare
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import available_controllers
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.phenomena import judge_all
from flexmpc.experiments.sweep import ProgressCallback, SweepRunner, Task

__all__ = ["RESULT_KEYS", "run_reproduction", "SIMULATION_MODULES"]

#: Top-level keys of ``results.json`` (besides ``meta``), one per table or figure.
RESULT_KEYS = ("table1", "table2", "table3", "fig8", "table4", "fig12", "fig13", "table5",
               "table6", "table7", "monte_carlo")

SIMULATION_MODULES = (table1, table2, table3, fig8, table4, fig12, fig13, table5, monte_carlo)


def _unique(tasks: list[Task]) -> list[Task]:
    seen: dict[str, Task] = {}
    for t in tasks:
        seen.setdefault(t.key, t)
    return list(seen.values())


def run_reproduction(
    config: ReproduceConfig,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: ProgressCallback | None = None,
    log: Callable[[str], None] | None = None,
    context: Context | None = None,
) -> dict[str, Any]:
    """Run every experiment and return the JSON-ready results.

    Parameters
    ----------
    config : ReproduceConfig
        :func:`~flexmpc.experiments.config.quick_config` or ``full_config``.
    workers : int
        1: serial; more: a local cluster of that many processes on 127.0.0.1.
    scheduler : str, optional
        Address of an existing dask scheduler.
    progress : callable, optional
        ``progress(label, done, total)`` after each task (labels ``identification``,
        ``simulations``, ``timing``).
    log : callable, optional
        Receives one-line status messages.
    context : Context, optional
        A model already identified (skips the identification).

    Returns
    -------
    dict
        One entry per :data:`RESULT_KEYS` and ``meta`` (settings, runner, times, failures).
    """
    say = log or (lambda _msg: None)
    t_start = time.perf_counter()
    times: dict[str, float] = {}
    if context is None:
        if progress is not None:
            progress("identification", 0, 1)
        say(f"identifying the model ({config.ident_samples} samples)")
        context = prepare(config)
        if progress is not None:
            progress("identification", 1, 1)
    times["identification_s"] = context.prepare_time_s
    sim_tasks = _unique([t for m in SIMULATION_MODULES for t in m.tasks(config, context)])
    timing_tasks = table6_7.tasks(config, context)
    with SweepRunner(workers=workers, scheduler=scheduler, progress=progress) as runner:
        say(f"{len(sim_tasks)} simulation tasks on {runner.mode} ({runner.n_workers} worker(s))")
        t0 = time.perf_counter()
        outcomes = runner.run(sim_tasks, label="simulations")
        times["simulations_s"] = time.perf_counter() - t0
        say(f"{len(timing_tasks)} timing tasks")
        t0 = time.perf_counter()
        outcomes.update(runner.run(timing_tasks, label="timing"))
        times["timing_s"] = time.perf_counter() - t0
        mode, n_workers = runner.mode, runner.n_workers
    results: dict[str, Any] = {}
    for m in SIMULATION_MODULES:
        results[m.KEY] = m.assemble(config, context, outcomes)
    results["table6"] = table6_7.assemble(config, context, outcomes)
    results["table7"] = table6_7.assemble_table7(config, context, outcomes)
    for key, section in results.items():
        label_twin(section, key, config)
    for key, verdict in judge_all(results).items():
        if isinstance(results.get(key), dict):
            results[key]["phenomenon"] = verdict
    failed = {k: o.error for k, o in outcomes.items() if not o.ok}
    times["total_s"] = time.perf_counter() - t_start
    task_time = sum(o.elapsed_s for o in outcomes.values())
    results["meta"] = {
        "config": config.to_dict(),
        "runner": {"mode": mode, "workers": n_workers, "scheduler": scheduler},
        "times_s": times,
        "task_time_s": task_time,
        "n_tasks": len(outcomes),
        "failed_tasks": failed,
        "controllers_available": list(available_controllers()),
        "platform": {"python": platform.python_version(), "machine": platform.machine(),
                     "processor": platform.processor() or platform.machine(),
                     "system": platform.system()},
        "citation": paper_values()["citation"],
        "control_model": {
            "note": "the controllers' model, identified over the working space; Table I and "
                    "Fig. 7 use the paper's box",
            "region": jsonable(getattr(context.model, "metadata_", {}).get("region")),
            "metrics": context.model_metrics,
        },
    }
    ordered = {k: results[k] for k in RESULT_KEYS}
    ordered["meta"] = results["meta"]
    return ordered
