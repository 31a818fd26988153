"""Table I: fit the comparison models (and the NN) on one training record, test them on one test
record, with the same lags, scaling and test samples."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from flexmpc.errors import InputError
from flexmpc.ident.comparison_models import (
    ArxModel,
    GmrModel,
    GpModel,
    LaggedModel,
    MsvrModel,
    SvrModel,
)
from flexmpc.ident.config import NarxConfig
from flexmpc.ident.dataset import IdentData
from flexmpc.ident.evaluation import evaluate_narx, rmse_summary
from flexmpc.ident.narx import NarxNet

__all__ = ["MODEL_NAMES", "TABLE1_MODELS", "make_model", "fit_and_evaluate", "compare_models"]

#: Every model name :func:`fit_and_evaluate` knows.
MODEL_NAMES = ("nn", "nn_multi_step", "arx", "gp", "gmr", "msvr", "svr")
#: The rows ``flexmpc identify --compare`` adds beside the identified NN.
TABLE1_MODELS = ("nn_multi_step", "arx", "gp", "gmr", "msvr", "svr")
#: Row labels.
LABELS = {
    "nn": "NN (NARX, LM, one-step)",
    "nn_multi_step": "NN (NARX, LM, 7-step)",
    "arx": "ARX(2,2)",
    "gp": "GP",
    "gmr": "GMR",
    "msvr": "MSVR",
    "svr": "SVR (per output)",
}


def make_model(name: str, *, seed: int = 0, gp_subset: int = 2000,
               kernel_subset: int = 2000) -> Any:
    """A fresh, unfitted model by name (see :data:`MODEL_NAMES`).

    Parameters
    ----------
    name : str
    seed : int
        Seed of weights or subsets.
    gp_subset : int
        Samples the GP conditions on.
    kernel_subset : int
        Samples of MSVR and SVR.
    """
    if name == "nn":
        return NarxNet(NarxConfig(seed=seed))
    if name == "nn_multi_step":
        return NarxNet(NarxConfig(seed=seed, training="multi_step"))
    models: dict[str, Any] = {
        "arx": lambda: ArxModel(),
        "gp": lambda: GpModel(subset=gp_subset, tune_subset=min(600, gp_subset), seed=seed),
        "gmr": lambda: GmrModel(seed=seed),
        "msvr": lambda: MsvrModel(subset=kernel_subset, seed=seed),
        "svr": lambda: SvrModel(subset=kernel_subset, seed=seed),
    }
    if name not in models:
        raise InputError(f"model name must be one of {MODEL_NAMES}, got {name!r}")
    return models[name]()


def fit_and_evaluate(
    name: str,
    train: IdentData,
    test: IdentData,
    *,
    seed: int = 0,
    gp_subset: int = 2000,
    kernel_subset: int = 2000,
    model: Any = None,
) -> dict[str, Any]:
    """Fit model ``name`` on ``train`` and measure its one-step RMSE on ``test``.

    Parameters
    ----------
    name : str
        One of :data:`MODEL_NAMES`.
    train, test : IdentData
    seed, gp_subset, kernel_subset
        See :func:`make_model`.
    model : optional
        A fitted model to test instead of fitting a new one (its ``fit_time_s`` is then None).

    Returns
    -------
    dict
        ``model``, ``label``, ``rmse_N`` (pooled over both ends), ``rmse_per_end_N``,
        ``fit_time_s``, ``predict_time_s`` (one-step prediction of the whole test record) and
        ``info`` (the model's settings, e.g. its subset).
    """
    fit_time_s = None
    if model is None:
        model = make_model(name, seed=seed, gp_subset=gp_subset, kernel_subset=kernel_subset)
        t0 = time.perf_counter()
        model.fit(train.u, train.y)
        fit_time_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    pred = model.predict(test.u, test.y)
    predict_time_s = time.perf_counter() - t0
    lag = model.max_lag
    r = rmse_summary(pred - test.y[lag:])
    out: dict[str, Any] = {
        "model": name,
        "label": LABELS.get(name, name),
        "rmse_N": r["mean"],
        "rmse_per_end_N": r["per_output"],
        "fit_time_s": fit_time_s,
        "predict_time_s": predict_time_s,
    }
    if isinstance(model, LaggedModel):
        out["info"] = dict(model.info_)
    else:
        ev = evaluate_narx(model, test.u, test.y, horizon_steps=model.config.horizon_steps)
        out["multi_step_rmse_N"] = ev["multi_step_rmse_N"]["mean"]
        out["free_run_rmse_N"] = ev["free_run_rmse_N"]["mean"]
        out["info"] = {"config": dataclasses.asdict(model.config)}
    return out


def compare_models(
    result: Any,
    *,
    names: tuple[str, ...] = TABLE1_MODELS,
    seed: int = 0,
    gp_subset: int = 2000,
    kernel_subset: int = 2000,
) -> list[dict[str, Any]]:
    """Table I rows: the identified NN of ``result`` and the models ``names``, same split.

    Parameters
    ----------
    result : IdentResult
        From :func:`~flexmpc.ident.identify_on_plant` or :func:`~flexmpc.ident.identify_on_data`.
    names : tuple of str

    Returns
    -------
    list of dict
        One :func:`fit_and_evaluate` record per model, the NN first (its ``fit_time_s`` that of
        the identification).
    """
    first = "nn" if result.model.config.training == "one_step" else "nn_multi_step"
    nn = fit_and_evaluate(first, result.train, result.test, model=result.model)
    nn["fit_time_s"] = result.metrics["fit_time_s"]
    rows = [nn]
    for name in names:
        if name == first:
            continue
        rows.append(
            fit_and_evaluate(name, result.train, result.test, seed=seed, gp_subset=gp_subset,
                             kernel_subset=kernel_subset)
        )
    return rows
