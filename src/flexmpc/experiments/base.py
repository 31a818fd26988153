"""What every experiment module shares: the context (identified model) and the ``run`` pattern.

Each experiment module defines ``KEY``, ``tasks(config, context) -> list[Task]`` and
``assemble(config, context, outcomes) -> dict``; :func:`run_module` runs its tasks on a
:class:`~flexmpc.experiments.sweep.SweepRunner` (serial if none is given) and assembles the
result.  Modules that share runs (Figs. 12 and 13, Tables VI and VII) give their tasks the same
keys, so the orchestrator runs each once.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np

from flexmpc._json import jsonable
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.model_spec import ModelSpec, narx_config
from flexmpc.experiments.plants import SIMULATION_SECTIONS, make_plant, twin_words
from flexmpc.experiments.records import round_list
from flexmpc.experiments.sweep import SweepRunner, TaskOutcome
from flexmpc.ident import PAPER_RANGES_V, identify_on_plant

__all__ = ["Context", "prepare", "run_module", "task_error", "outcome_value", "label_twin"]


@dataclass
class Context:
    """The identified models and what the experiments need to know about them.

    Attributes
    ----------
    model : NarxNet
        The network the controllers use: identified on the run's twin
        (``config.plant_variant``) over the default working space (6-20 N, splits up to
        4 N), as ``flexmpc identify`` does, with the lag order of ``config.ident_lags``
        (chosen by measurement where it lists several).
    ident_metrics : dict
        Test metrics (one-step, multi-step, free-run RMSE; fit and predict times) of the
        network identified in the paper's box (inner 4-5.5 V, outer 0.5-1.5 V) at the paper's
        lags (2): Table I's row, beside comparison models with the same lags.
    fig7 : dict
        Test-set traces of that network for Fig. 7: ``time_s``, ``y_N`` (actual),
        ``prediction_N`` (one step ahead), downsampled.
    prepare_time_s : float
    model_metrics : dict
        Test metrics of :attr:`model` (over the working space).
    """
    model: Any
    ident_metrics: dict[str, Any]
    fig7: dict[str, Any] = field(default_factory=dict)
    prepare_time_s: float = 0.0
    model_metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def spec(self) -> ModelSpec:
        """The model as plain arrays: what the tasks receive (:class:`ModelSpec`)."""
        if not hasattr(self, "_spec"):
            self._spec = ModelSpec.from_model(self.model)
        return self._spec


def prepare(config: ReproduceConfig, *, fig7_seconds: float = 20.0) -> Context:
    """Identify on the run's twin (``config.plant_variant``): the controllers' model over the working space (as
    ``flexmpc identify`` does by default), and Table I's in the paper's box, keeping the Fig. 7
    traces of its test split.

    Parameters
    ----------
    config : ReproduceConfig
        ``ident_samples`` pulse-train samples, 80/20 split, ``seed``.
    fig7_seconds : float
        Length of the test-set excerpt kept for Fig. 7, s.
    """
    t0 = time.perf_counter()
    paper = identify_on_plant(
        make_plant(config.plant(), seed=config.seed), n_samples=config.ident_samples,
        seed=config.seed, config=narx_config(config), ranges_V=PAPER_RANGES_V)
    fig7 = _fig7_traces(paper.model, paper.test, fig7_seconds)
    cfg = narx_config(config)
    if len(config.ident_lags) == 1:
        lag = config.ident_lags[0]
        cfg = dataclasses.replace(cfg, n_u=lag, n_y=lag)
    ws = identify_on_plant(
        make_plant(config.plant(), seed=config.seed), n_samples=config.ident_samples,
        seed=config.seed, config=cfg,
        lag_candidates=config.ident_lags if len(config.ident_lags) > 1 else None)
    return Context(model=ws.model, ident_metrics=jsonable(paper.metrics), fig7=fig7,
                   prepare_time_s=time.perf_counter() - t0, model_metrics=jsonable(ws.metrics))


def _fig7_traces(model: Any, test: Any, seconds: float) -> dict[str, Any]:
    n = min(test.n_samples, int(round(seconds / test.period_s)) + model.max_lag)
    u, y = test.u[:n], test.y[:n]
    pred = model.predict(u, y)
    lag = model.max_lag
    t = test.time_s[lag:n] - test.time_s[0]
    err = y[lag:n] - pred
    return {
        "time_s": round_list(t, 3),
        "y_N": round_list(y[lag:n]),
        "prediction_N": round_list(pred),
        "error_N": round_list(err),
        "rmse_N": np.sqrt(np.mean(err**2, axis=0)).tolist(),
    }


def task_error(outcome: TaskOutcome | None) -> str | None:
    """The error of a task, or None if it ran."""
    if outcome is None:
        return "not run"
    return outcome.error


def outcome_value(outcomes: dict[str, TaskOutcome], key: str) -> Any:
    """The value of task ``key``, or None if it failed or did not run."""
    o = outcomes.get(key)
    return None if o is None or not o.ok else o.value


def run_module(
    module: ModuleType,
    config: ReproduceConfig,
    context: Context | None = None,
    runner: SweepRunner | None = None,
) -> dict[str, Any]:
    """Run one experiment module: its tasks (serially unless ``runner`` is given), then assemble.

    Parameters
    ----------
    module : module
        An experiment module (``tasks`` and ``assemble``).
    config : ReproduceConfig
    context : Context, optional
        The identified model (identified now if not given).
    runner : SweepRunner, optional
        An entered runner; serial in this process if not given.
    """
    if context is None:
        context = prepare(config)
    tasks = module.tasks(config, context)
    if runner is None:
        with SweepRunner(workers=1) as serial:
            outcomes = serial.run(tasks, label=module.KEY)
    else:
        outcomes = runner.run(tasks, label=module.KEY)
    return label_twin(module.assemble(config, context, outcomes), module.KEY, config)


def label_twin(section: Any, key: str, config: ReproduceConfig) -> Any:
    """Record in the results section ``key`` the twin it ran on, in words (``twin``:
    :func:`~flexmpc.experiments.plants.twin_words` of ``config.plant_variant``), which the
    labels of its figures and the report's text name; returns the section."""
    if isinstance(section, dict):
        section["twin"] = twin_words(config.plant_variant, simulation=key in SIMULATION_SECTIONS)
    return section
