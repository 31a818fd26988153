"""Comparison models (Table I): the shared interface, MSVR's solver, and the runner."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.errors import InputError
from flexmpc.ident.comparison import fit_and_evaluate, make_model
from flexmpc.ident.comparison_models import (
    ArxModel,
    GmrModel,
    GpModel,
    MsvrModel,
    SvrModel,
    random_subset,
)
from flexmpc.ident.msvr import msvr_fit, rbf_kernel


@pytest.fixture(scope="module")
def split(twin_record):
    return twin_record.split(0.2)


def _persistence_rmse(test):
    return float(np.sqrt(np.mean((test.y[1:-1] - test.y[2:]) ** 2)))


@pytest.mark.parametrize(
    "factory",
    [
        lambda: ArxModel(),
        lambda: GpModel(subset=800, tune_subset=200),
        lambda: GmrModel(n_components=4, subset=1500),
        lambda: MsvrModel(subset=400),
        lambda: SvrModel(subset=400),
    ],
    ids=["arx", "gp", "gmr", "msvr", "svr"],
)
def test_models_share_the_interface_and_beat_persistence(split, factory):
    train, test = split
    model = factory().fit(train.u, train.y)
    pred = model.predict(test.u, test.y)
    assert pred.shape == (test.n_samples - 2, 2)
    rmse = float(np.sqrt(np.mean((pred - test.y[2:]) ** 2)))
    assert rmse < 0.6 * _persistence_rmse(test), rmse
    # the scaling is that of the NN: fitted on the training record only
    np.testing.assert_array_equal(model.scaler_.y_min_, train.y.min(axis=0))


def test_arx_recovers_a_linear_system():
    rng = np.random.default_rng(0)
    n = 500
    u = rng.uniform(-1, 1, size=(n, 2))
    y = np.zeros((n, 2))
    for k in range(2, n):
        y[k] = 0.5 * y[k - 1] - 0.1 * y[k - 2] + 0.3 * u[k - 1] + 0.2 * u[k - 2][::-1] + 1.0
    model = ArxModel().fit(u, y)
    np.testing.assert_allclose(model.predict(u, y), y[2:], atol=1e-9)


def test_msvr_with_zero_tube_is_kernel_ridge_regression():
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, size=(40, 3))
    y = np.column_stack([np.sin(2 * x[:, 0]), x[:, 1] * x[:, 2]])
    k = rbf_kernel(x, x, 0.8)
    c = 5.0
    res = msvr_fit(k, y, c=c, eps=0.0, tol=1e-12)
    ridge = np.linalg.solve(k + np.eye(40) / (2 * c), y)
    np.testing.assert_allclose(res.beta, ridge, rtol=1e-8, atol=1e-10)


def test_msvr_objective_never_rises_and_the_tube_spares_samples():
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, size=(120, 2))
    y = np.column_stack([x[:, 0] ** 2, np.cos(x[:, 1])]) + 0.01 * rng.normal(size=(120, 2))
    res = msvr_fit(rbf_kernel(x, x, 0.7), y, c=50.0, eps=0.05)
    obj = np.array(res.objective)
    assert np.all(np.diff(obj) <= 1e-12)
    assert 0 < res.n_support < 120
    # the loss is on the error norm: the two outputs share one set of support vectors
    assert np.array_equal(np.any(res.beta != 0, axis=1), np.all(res.beta != 0, axis=1))


def test_random_subset_is_seeded_and_covers_every_pulse_phase():
    idx = random_subset(40_000, 2000, 0)
    np.testing.assert_array_equal(idx, random_subset(40_000, 2000, 0))
    assert idx.size == 2000 and np.all(np.diff(idx) > 0)
    assert set(idx % 100) == set(range(100))
    np.testing.assert_array_equal(random_subset(10, 50, 0), np.arange(10))


def test_fit_and_evaluate_reports_table1_fields(split):
    train, test = split
    row = fit_and_evaluate("arx", train, test)
    assert set(row) >= {"model", "rmse_N", "rmse_per_end_N", "fit_time_s", "predict_time_s"}
    pred = ArxModel().fit(train.u, train.y).predict(test.u, test.y)
    assert row["rmse_N"] == pytest.approx(float(np.sqrt(np.mean((pred - test.y[2:]) ** 2))))
    with pytest.raises(InputError, match="model name"):
        make_model("lstm")


def test_comparison_models_refuse_bad_input(split):
    train, _ = split
    with pytest.raises(InputError, match="not fitted"):
        ArxModel().predict(train.u, train.y)
    with pytest.raises(InputError, match="n_y"):
        ArxModel(n_y=0)
    with pytest.raises(InputError, match=r"u must have shape \(n, 2\)"):
        ArxModel().fit(train.u[:, :1], train.y)
