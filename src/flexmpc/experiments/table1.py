"""Table I and Fig. 7: accuracy and running time of the NN against the comparison models.

The NN row is the identification of the run's context (the model every controller uses).  The
other rows fit the comparison models of :mod:`flexmpc.ident` (ARX, GP, GMR, MSVR: those it
offers) on the same pulse-train record, lags, scaling and test split, each in its own task.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from flexmpc._json import jsonable
from flexmpc.errors import InputError
from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import make_plant
from flexmpc.experiments.sweep import Task, TaskOutcome
from flexmpc.ident import comparison_models as cm
from flexmpc.ident import excitation_data
from flexmpc.ident.comparison import fit_and_evaluate

__all__ = ["KEY", "tasks", "assemble", "run", "compare_model"]

KEY = "table1"

#: Our model names against the paper's row labels (the paper's "GMM" is mixture regression).
PAPER_LABELS = {"nn": "NN", "gp": "GP", "gmr": "GMM", "msvr": "MSVR"}
LABELS = {"arx": "linear ARX(2,2)", "gp": "GP", "gmr": "GMR (GMM)", "msvr": "MSVR",
          "svr": "SVR (per output)"}


def _make_model(name: str, seed: int, kernel_subset: int, gmr_subset: int | None) -> Any:
    """The comparison model ``name`` of :mod:`flexmpc.ident.comparison_models`."""
    makers = {
        "arx": lambda: cm.ArxModel(),
        "gp": lambda: cm.GpModel(subset=kernel_subset, tune_subset=min(600, kernel_subset),
                                 seed=seed),
        "gmr": lambda: cm.GmrModel(subset=gmr_subset, seed=seed),
        "msvr": lambda: cm.MsvrModel(subset=kernel_subset),
        "svr": lambda: cm.SvrModel(subset=kernel_subset),
    }
    if name not in makers:
        raise InputError(f"table1 model must be one of {', '.join(makers)}, got {name!r}")
    return makers[name]()


def compare_model(name: str, n_samples: int, seed: int, gp_subset: int,
                  gmr_subset: int | None = None, plant: dict[str, Any] | None = None
                  ) -> dict[str, Any]:
    """Fit comparison model ``name`` on the seeded pulse-train record and test it (a task).

    The record, split (80/20, chronological), lags and scaling are those of the NN.  Kernel
    models (GP, MSVR, SVR) condition on ``gp_subset`` evenly strided training samples, the
    mixture's EM on ``gmr_subset`` (None: all).

    Returns
    -------
    dict
        ``rmse_N`` (pooled over both ends), ``rmse_per_end_N``, ``fit_time_s``,
        ``predict_time_s`` (one-step prediction of the test split), ``info``; or an
        ``unavailable`` record.
    """
    model = _make_model(name, seed, gp_subset, gmr_subset)

    data = excitation_data(make_plant(plant, seed=seed), n_samples=n_samples, seed=seed)
    train, test = data.split(0.2)
    t0 = time.perf_counter()
    model.fit(train.u, train.y)
    fit_s = time.perf_counter() - t0
    ev = fit_and_evaluate(name, train, test, model=model)
    return jsonable({
        "label": LABELS.get(name, name.upper()),
        "rmse_N": ev["rmse_N"], "rmse_per_end_N": ev["rmse_per_end_N"],
        "fit_time_s": fit_s, "predict_time_s": ev["predict_time_s"],
        "info": {k: v for k, v in ev["info"].items() if k != "warnings"},
    })


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """One task per comparison model."""
    return [
        Task(f"table1/{name}", compare_model,
             {"name": name, "n_samples": config.ident_samples, "seed": config.seed,
              "gp_subset": config.table1_gp_subset, "gmr_subset": config.table1_gmr_subset,
              "plant": config.plant()},
             cost_s={"gp": 60.0, "gmr": 30.0, "msvr": 20.0}.get(name, 3.0))
        for name in config.table1_models
    ]


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """Table I rows (ours and the paper's) and the Fig. 7 traces."""
    m = context.ident_metrics
    rows = [{
        "model": "nn",
        "label": "NN (NARX, LM)",
        "rmse_N": m["one_step_rmse_N"]["mean"],
        "rmse_per_end_N": m["one_step_rmse_N"]["per_output"],
        "multi_step_rmse_N": m.get("multi_step_rmse_N", {}).get("mean"),
        "free_run_rmse_N": m.get("free_run_rmse_N", {}).get("mean"),
        "fit_time_s": m.get("fit_time_s"),
        "predict_time_s": m.get("predict_time_s"),
    }]
    for name in config.table1_models:
        key = f"table1/{name}"
        value = outcome_value(outcomes, key)
        if value is None:
            rows.append({"model": name, "status": "error", "reason": task_error(outcomes.get(key))})
        else:
            rows.append({"model": name, **value})
    paper = paper_values()["table1"]
    return {
        "caption": "One-step test RMSE and running time of the predictive models",
        "rows": rows,
        "n_samples": config.ident_samples,
        "test_fraction": 0.2,
        "identification": m,
        "fig7": context.fig7,
        "paper": paper,
        "paper_labels": PAPER_LABELS,
    }


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """Table I on its own (identifies the model if no context is given)."""
    return run_module(sys.modules[__name__], config, context, runner)
