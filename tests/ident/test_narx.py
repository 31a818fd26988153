"""NarxNet: fitting, prediction, free run, Jacobians, scaling and input refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexmpc.errors import InputError
from flexmpc.ident import NarxConfig, NarxNet


def test_learned_attributes_have_the_paper_shapes(small_net):
    assert small_net.w1_.shape == (7, 8)
    assert small_net.b1_.shape == (7,)
    assert small_net.w2_.shape == (2, 7)
    assert small_net.b2_.shape == (2,)
    for name in ("u_min_", "u_max_", "y_min_", "y_max_"):
        assert getattr(small_net.scaler_, name).shape == (2,)


def test_scaler_is_fitted_on_the_training_data_only(twin_record, small_net):
    u_tr, y_tr = twin_record.u[:3200], twin_record.y[:3200]
    sc = small_net.scaler_
    np.testing.assert_array_equal(sc.u_min_, u_tr.min(axis=0))
    np.testing.assert_array_equal(sc.y_max_, y_tr.max(axis=0))
    np.testing.assert_allclose(small_net.scale_y(y_tr).min(axis=0), [-1, -1])
    np.testing.assert_allclose(small_net.scale_u(u_tr).max(axis=0), [1, 1])
    np.testing.assert_allclose(small_net.unscale_y(small_net.scale_y(y_tr)), y_tr, rtol=1e-13)


def test_one_step_prediction_beats_persistence_on_test_data(twin_record, small_net):
    u, y = twin_record.u[3200:], twin_record.y[3200:]
    pred = small_net.predict(u, y)
    assert pred.shape == (u.shape[0] - 2, 2)
    rmse = np.sqrt(np.mean((pred - y[2:]) ** 2))
    persistence = np.sqrt(np.mean((y[1:-1] - y[2:]) ** 2))
    assert rmse < 0.5 * persistence
    assert rmse < 0.08


def test_predict_equals_equation_2_on_the_features(twin_record, small_net):
    u, y = twin_record.u[3200:3260], twin_record.y[3200:3260]
    x = small_net.features(u, y)
    k = 10
    xk = np.concatenate(
        [small_net.scale_y(y[k - 1]), small_net.scale_y(y[k - 2]),
         small_net.scale_u(u[k - 1]), small_net.scale_u(u[k - 2])]
    )
    np.testing.assert_allclose(x[k - 2], xk, rtol=1e-14)
    ys = small_net.w2_ @ np.tanh(small_net.w1_ @ xk + small_net.b1_) + small_net.b2_
    np.testing.assert_allclose(small_net.predict(u, y)[k - 2], small_net.unscale_y(ys), rtol=1e-13)


def test_simulate_feeds_back_its_own_outputs(twin_record, small_net):
    u, y = twin_record.u[3200:3300], twin_record.y[3200:3300]
    sim = small_net.simulate(u, y[:2])
    assert sim.shape == u.shape
    np.testing.assert_array_equal(sim[:2], y[:2])
    # re-predicting one step from the simulated outputs reproduces the simulation
    np.testing.assert_allclose(small_net.predict(u, sim), sim[2:], rtol=1e-12, atol=1e-12)
    # and the horizon prediction from the start equals the free run
    ph = small_net.predict_horizon(u, y, 98)
    np.testing.assert_allclose(ph[0], sim[2:], rtol=1e-12, atol=1e-12)


def test_predict_horizon_shape_and_first_step(twin_record, small_net):
    u, y = twin_record.u[3200:3300], twin_record.y[3200:3300]
    ph = small_net.predict_horizon(u, y, 7)
    assert ph.shape == (100 - 2 - 7 + 1, 7, 2)
    np.testing.assert_allclose(ph[:, 0], small_net.predict(u, y)[: ph.shape[0]], rtol=1e-12)


def test_model_jacobians_match_finite_differences(twin_record, small_net):
    x = small_net.features(twin_record.u[3200:3210], twin_record.y[3200:3210])[3]
    jac = small_net.jacobian_inputs(x)
    assert jac.shape == (2, 8)
    eps = 1e-6
    for i in range(8):
        xp, xm = x.copy(), x.copy()
        xp[i] += eps
        xm[i] -= eps
        fd = (small_net.output_scaled(xp) - small_net.output_scaled(xm)) / (2 * eps)
        np.testing.assert_allclose(jac[:, i], fd, atol=1e-8)
    jw = small_net.jacobian_weights(x)
    assert jw.shape == (2, 79)
    theta = small_net.theta_
    p = 5
    tp = theta.copy()
    tp[p] += eps
    moved = NarxNet.from_weights(small_net.config, _unpack(tp), small_net.scaler_)
    np.testing.assert_allclose(
        jw[:, p], (moved.output_scaled(x) - small_net.output_scaled(x)) / eps, atol=1e-5
    )


def _unpack(theta):
    from flexmpc.ident import network as nw

    return nw.unpack(theta, 7, 8)


def test_fit_is_reproducible_with_a_seed_and_depends_on_it(twin_record):
    u, y = twin_record.u[:1000], twin_record.y[:1000]
    cfg = NarxConfig(max_iter=5, restarts=1, seed=3)
    a = NarxNet(cfg).fit(u, y)
    b = NarxNet(cfg).fit(u, y)
    c = NarxNet(dataclasses.replace(cfg, seed=4)).fit(u, y)
    np.testing.assert_array_equal(a.theta_, b.theta_)
    assert not np.allclose(a.theta_, c.theta_)


def test_restarts_keep_the_lowest_validation_cost(twin_record):
    u, y = twin_record.u[:1500], twin_record.y[:1500]
    net = NarxNet(NarxConfig(max_iter=8, restarts=3, seed=1)).fit(u, y)
    vals = [r["val_cost"] for r in net.fit_info_["restarts"]]
    assert net.fit_info_["best_restart"] == int(np.argmin(vals))


def test_multi_step_training_lowers_the_horizon_error(twin_record):
    from flexmpc.ident import network as nw

    u, y = twin_record.u[:3200], twin_record.y[:3200]
    base = NarxConfig(max_iter=30, restarts=1, seed=0, horizon_steps=7, multi_step_max_iter=15,
                      val_fraction=0.0)
    one = NarxNet(base).fit(u, y)
    multi = NarxNet(dataclasses.replace(base, training="multi_step")).fit(u, y)
    info = multi.fit_info_["multi_step"]
    assert info["horizon_steps"] == 7 and info["iterations"] > 0
    # same data, same scaler: compare the stacked 7-step training cost of both weight sets
    np.testing.assert_array_equal(one.scaler_.y_min_, multi.scaler_.y_min_)
    us, ys = one.scale_u(u), one.scale_y(y)
    starts = np.arange(2, 3200 - 7 + 1, base.horizon_stride)
    target = ys[starts[:, None] + np.arange(7)]

    def cost(net):
        yh, _ = nw.horizon_rollout(net.weights_, us, ys, starts, 7, 2, 2)
        return float(np.sum((yh - target) ** 2))

    assert cost(multi) == pytest.approx(info["cost"], rel=1e-9)
    assert cost(multi) < 0.95 * cost(one)


def test_config_refuses_bad_values():
    with pytest.raises(InputError, match="hidden"):
        NarxConfig(hidden=0)
    with pytest.raises(InputError, match="training"):
        NarxConfig(training="free_run")
    with pytest.raises(InputError, match="val_fraction"):
        NarxConfig(val_fraction=0.9)
    with pytest.raises(InputError, match="n_y"):
        NarxConfig(n_y=True)


def test_bad_signals_are_refused_naming_the_argument(small_net):
    good = np.ones((10, 2))
    with pytest.raises(InputError, match=r"u must have shape \(n, 2\)"):
        small_net.predict(np.ones((10, 3)), good)
    bad = good.copy()
    bad[4, 1] = np.nan
    with pytest.raises(InputError, match=r"y\[4, 1\] must be finite"):
        small_net.predict(good, bad)
    with pytest.raises(InputError, match="same shape"):
        small_net.predict(np.ones((9, 2)), good)
    with pytest.raises(InputError, match="y0 must have shape"):
        small_net.simulate(good, np.ones((3, 2)))
    with pytest.raises(InputError, match="x_scaled"):
        small_net.jacobian_inputs(np.ones(7))
    with pytest.raises(InputError, match="not fitted"):
        NarxNet().predict(good, good)
    with pytest.raises(InputError, match="at least"):
        NarxNet().fit(np.ones((10, 2)), np.ones((10, 2)))
