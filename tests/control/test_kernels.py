"""The compiled kernels equal their numpy references; gradients and Jacobians equal finite
differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.control import kernels as K
from flexmpc.control import kernels_ref as R
from flexmpc.narx import NarxWeights
from tests.conftest import examples


def problem(rng, *, n_y=2, n_u=2, p=7, m=2, n_fix=0, extra_rows=0, edge=np.inf):
    w = NarxWeights.random(rng, n_y=n_y, n_u=n_u)
    h = p + extra_rows
    pb = {
        "w1": w.w1, "b1": w.b1, "w2": w.w2, "b2": w.b2,
        "y_hist": rng.uniform(-1, 1, (n_y, 2)), "u_hist": rng.uniform(-1, 1, (n_u, 2)),
        "u_fix": rng.uniform(-1, 1, (1, 2)), "n_fix": n_fix, "edge": edge,
        "U": rng.uniform(-0.8, 0.8, (m, 2)), "target": rng.uniform(-1, 1, (h, 2)),
        "weight": np.ones((h, 2)), "lam": 0.1,
    }
    pb["u_prev"] = pb["u_fix"][0].copy() if n_fix else pb["u_hist"][0].copy()
    ws = K.Workspace(w.hidden, n_y, n_u, h, m)
    return pb, ws


def args(pb, U=None):
    return (pb["w1"], pb["b1"], pb["w2"], pb["b2"], pb["y_hist"], pb["u_hist"], pb["u_fix"],
            pb["n_fix"], pb["edge"], pb["U"] if U is None else U)


#: Problem shapes; the last three put features beyond the box edge 0.5 (the random states and
#: plans reach 1), so the first-order extension is exercised.
SHAPES = [dict(), dict(n_fix=1), dict(n_y=3, n_u=1, p=5, m=3), dict(n_y=1, n_u=3, p=2, m=1),
          dict(p=12, m=4, n_fix=1), dict(edge=0.5), dict(n_fix=1, edge=0.5),
          dict(n_y=3, n_u=1, p=5, m=3, edge=0.7)]


@pytest.mark.parametrize("shape", SHAPES)
def test_rollout_cost_and_gradient_equal_reference(rng, shape):
    pb, ws = problem(rng, **shape)
    cost = K.cost_grad(*args(pb), pb["target"], pb["weight"], pb["lam"], pb["u_prev"], ws.grad,
                       ws.x, ws.hid, ws.dlt, ws.gy, ws.ypred)
    y_ref, _, _ = R.rollout_ref(*args(pb), pb["target"].shape[0])
    c_ref, g_ref = R.cost_grad_ref(*args(pb), pb["target"], pb["weight"], pb["lam"], pb["u_prev"])
    np.testing.assert_allclose(ws.ypred, y_ref, rtol=0, atol=1e-13)
    assert cost == pytest.approx(c_ref, rel=1e-13)
    np.testing.assert_allclose(ws.grad, g_ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("shape", SHAPES)
def test_gradient_matches_central_differences(rng, shape):
    pb, ws = problem(rng, **shape)
    K.cost_grad(*args(pb), pb["target"], pb["weight"], pb["lam"], pb["u_prev"], ws.grad, ws.x,
                ws.hid, ws.dlt, ws.gy, ws.ypred)
    h = 1e-6
    fd = np.zeros_like(pb["U"])
    for idx in np.ndindex(*pb["U"].shape):
        e = np.zeros_like(pb["U"])
        e[idx] = h
        cp = R.cost_ref(*args(pb, pb["U"] + e), pb["target"], pb["weight"], pb["lam"],
                        pb["u_prev"])
        cm = R.cost_ref(*args(pb, pb["U"] - e), pb["target"], pb["weight"], pb["lam"],
                        pb["u_prev"])
        fd[idx] = (cp - cm) / (2 * h)
    np.testing.assert_allclose(ws.grad, fd, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("shape", SHAPES)
def test_jacobian_equals_reference_and_differences(rng, shape):
    pb, ws = problem(rng, **shape)
    K.jacobian(*args(pb), ws.x, ws.hid, ws.dlt, ws.ypred, ws.sens, ws.dx, ws.a)
    horizon = pb["target"].shape[0]
    np.testing.assert_allclose(ws.sens, R.jacobian_ref(*args(pb), horizon), atol=1e-13)
    h = 1e-6
    for q in range(pb["U"].size):
        e = np.zeros(pb["U"].size)
        e[q] = h
        yp, _, _ = R.rollout_ref(*args(pb, pb["U"] + e.reshape(-1, 2)), horizon)
        ym, _, _ = R.rollout_ref(*args(pb, pb["U"] - e.reshape(-1, 2)), horizon)
        np.testing.assert_allclose(ws.sens[:, :, q], (yp - ym) / (2 * h), atol=1e-7)


@pytest.mark.parametrize("shape", SHAPES[:3] + SHAPES[5:])
def test_solvers_equal_reference(rng, shape):
    pb, ws = problem(rng, **shape)
    lo, hi = -np.ones(2), np.ones(2)
    common = (pb["target"], pb["weight"], pb["lam"], pb["u_prev"], lo, hi)
    U = pb["U"].copy()
    cost, it = K.solve_gd(*args(pb, U), *common, 50, 0.05, 0.0, ws.grad, ws.x, ws.hid, ws.dlt,
                          ws.gy, ws.ypred)
    U_ref, c_ref, it_ref = R.solve_gd_ref(*args(pb), *common, 50, 0.05, 0.0)
    np.testing.assert_allclose(U, U_ref, atol=1e-12)
    assert (cost, it) == (pytest.approx(c_ref, rel=1e-12), it_ref)

    U = pb["U"].copy()
    cost, it = K.solve_gn(*args(pb, U), *common, 10, 1e-3, 1e-12, ws.x, ws.hid, ws.dlt,
                          ws.ypred, ws.sens, ws.dx, ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step,
                          ws.trial)
    U_ref, c_ref, it_ref = R.solve_gn_ref(*args(pb), *common, 10, 1e-3, 1e-12)
    np.testing.assert_allclose(U, U_ref, atol=1e-10)
    assert cost == pytest.approx(c_ref, rel=1e-10)
    assert it == it_ref


def late_scenario(rng, pb):
    """The late scenario's inputs of ``pb``: the history one period older (a new oldest row),
    ``u(k-1)`` then the fixed input."""
    older = rng.uniform(-1, 1, (1, 2))
    u_hist_b = np.ascontiguousarray(np.vstack([pb["u_hist"][1:], older]))
    u_fix_b = np.vstack([pb["u_hist"][:1], pb["u_fix"][:1]])
    return u_hist_b, u_fix_b, pb["n_fix"] + 1


@pytest.mark.parametrize("omega", [0.0, 0.5, 2.0])
@pytest.mark.parametrize("shape", SHAPES[:3] + SHAPES[5:])
def test_two_delay_solver_equals_reference(rng, shape, omega):
    pb, ws = problem(rng, **shape)
    u_hist_b, u_fix_b, n_fix_b = late_scenario(rng, pb)
    lo, hi = -np.ones(2), np.ones(2)
    common = (pb["target"], pb["weight"], pb["lam"], pb["u_prev"], lo, hi)
    U = pb["U"].copy()
    cost, it = K.solve_gn_two_delays(
        *args(pb, U), *common, 10, 1e-3, 1e-12, ws.x, ws.hid, ws.dlt, ws.ypred, ws.sens, ws.dx,
        ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step, ws.trial, u_hist_b, u_fix_b, n_fix_b, omega,
        ws.x_late, ws.hid_late, ws.dlt_late, ws.ypred_late, ws.sens_late)
    U_ref, c_ref, it_ref = R.solve_gn_ref(*args(pb), *common, 10, 1e-3, 1e-12,
                                          late=(u_hist_b, u_fix_b, n_fix_b, omega))
    np.testing.assert_allclose(U, U_ref, atol=1e-10)
    assert cost == pytest.approx(c_ref, rel=1e-10)
    assert it == it_ref
    # on return the nominal scenario's rollout is in the workspace (the one-step prediction
    # the estimator compares with the next reading)
    y_nom, _, _ = R.rollout_ref(*args(pb, U), pb["target"].shape[0])
    np.testing.assert_allclose(ws.ypred, y_nom, atol=1e-12)


def test_late_scenario_is_the_plant_one_period_slower(rng):
    """The late scenario's prediction is what the network predicts when every input reaches it
    one period later: the rollout of the inputs delayed by one (u(k-1) applied at k, the plan
    from k+1)."""
    pb, _ = problem(rng, n_y=2, n_u=3, p=6, m=2)
    u_hist_b, u_fix_b, n_fix_b = late_scenario(rng, pb)
    h = pb["target"].shape[0]
    y_late, _, _ = R.rollout_ref(pb["w1"], pb["b1"], pb["w2"], pb["b2"], pb["y_hist"], u_hist_b,
                                 u_fix_b, n_fix_b, pb["edge"], pb["U"], h)
    nominal = R.input_sequence(pb["u_hist"], pb["u_fix"], 0, pb["U"], h + 1)
    late = R.input_sequence(u_hist_b, u_fix_b, 1, pb["U"], h + 1)
    # the late input sequence is the nominal one, one period later
    np.testing.assert_array_equal(late[1:], nominal[:-1])
    cost_nom = R.two_delay_cost_ref(*args(pb), pb["target"], pb["weight"], pb["lam"],
                                    pb["u_prev"])
    cost_two = R.two_delay_cost_ref(*args(pb), pb["target"], pb["weight"], pb["lam"],
                                    pb["u_prev"], (u_hist_b, u_fix_b, n_fix_b, 0.5))
    assert cost_two == pytest.approx(
        cost_nom + 0.5 * np.sum((pb["target"] - y_late) ** 2), rel=1e-12)


@pytest.mark.parametrize("edge", [np.inf, 0.5])
@pytest.mark.parametrize(("eta", "backtracks"), [(0.05, 0), (0.05, 20), (5.0, 20)])
def test_augmented_lagrangian_equals_reference(rng, edge, eta, backtracks):
    pb, ws = problem(rng, extra_rows=3, edge=edge)
    lo, hi = -np.ones(2), np.ones(2)
    lagr = np.zeros_like(pb["target"])
    U = pb["U"].copy()
    cost, resid, _ = K.solve_gd_al(*args(pb, U), pb["target"], 7, pb["lam"], pb["u_prev"], lo,
                                   hi, 3, 40, eta, 10.0, backtracks, 1e-4, lagr, ws.target_al,
                                   ws.weight_al, ws.grad, ws.trial, ws.x, ws.hid, ws.dlt, ws.gy,
                                   ws.ypred)
    U_ref, c_ref, r_ref, l_ref = R.solve_gd_al_ref(*args(pb), pb["target"], 7, pb["lam"],
                                                   pb["u_prev"], lo, hi, 3, 40, eta, 10.0,
                                                   np.zeros_like(pb["target"]), backtracks,
                                                   1e-4)
    np.testing.assert_allclose(U, U_ref, atol=1e-12)
    np.testing.assert_allclose(lagr, l_ref, atol=1e-10)
    assert cost == pytest.approx(c_ref, rel=1e-12)
    assert resid == pytest.approx(r_ref, rel=1e-12)


@pytest.mark.parametrize("edge", [np.inf, 0.5])
def test_minmax_equals_reference_and_bounds_every_scenario(rng, edge):
    pb, ws = problem(rng, edge=edge)
    lo, hi = -np.ones(2), np.ones(2)
    b2_set = pb["b2"] + 0.1 * np.array([[0, 0], [1, 1], [1, -1], [-1, 1], [-1, -1]])
    U = pb["U"].copy()
    worst, _ = K.solve_minmax_gd(pb["w1"], pb["b1"], pb["w2"], b2_set, *args(pb, U)[4:],
                                 pb["target"], pb["weight"], pb["lam"], pb["u_prev"], lo, hi, 40,
                                 0.05, ws.grad, ws.grad_best, ws.trial, ws.x, ws.hid, ws.dlt,
                                 ws.gy, ws.ypred)
    U_ref, w_ref = R.solve_minmax_gd_ref(pb["w1"], pb["b1"], pb["w2"], b2_set,
                                         *args(pb)[4:9], pb["U"], pb["target"], pb["weight"],
                                         pb["lam"], pb["u_prev"], lo, hi, 40, 0.05)
    np.testing.assert_allclose(U, U_ref, atol=1e-12)
    assert worst == pytest.approx(w_ref, rel=1e-12)
    costs = [R.cost_ref(pb["w1"], pb["b1"], pb["w2"], b, *args(pb, U)[4:], pb["target"],
                        pb["weight"], pb["lam"], pb["u_prev"]) for b in b2_set]
    assert max(costs) == pytest.approx(worst, rel=1e-12)


def test_online_weight_step_equals_reference_and_reduces_the_error(rng):
    w = NarxWeights.random(rng)
    x, y = rng.uniform(-1, 1, 8), rng.uniform(-1, 1, 2)
    arrays = [w.w1.copy(), w.b1.copy(), w.w2.copy(), w.b2.copy()]
    err = K.online_weight_step(*arrays, x, y, 0.01, np.zeros(w.hidden))
    ref = R.online_weight_step_ref(w.w1, w.b1, w.w2, w.b2, x, y, 0.01)
    for got, want in zip(arrays, ref[:4], strict=True):
        np.testing.assert_allclose(got, want, atol=1e-14)
    assert err == pytest.approx(ref[4])
    after = R.online_weight_step_ref(*arrays, x, y, 0.0)[4]
    assert after < err


def test_gd_respects_the_box_and_lowers_the_cost(rng):
    pb, ws = problem(rng)
    lo, hi = np.array([-0.2, -0.3]), np.array([0.1, 0.4])
    U = np.clip(pb["U"], lo, hi)
    c0 = R.cost_ref(*args(pb, U), pb["target"], pb["weight"], pb["lam"], pb["u_prev"])
    cost, _ = K.solve_gd(*args(pb, U), pb["target"], pb["weight"], pb["lam"], pb["u_prev"], lo,
                         hi, 200, 0.05, 0.0, ws.grad, ws.x, ws.hid, ws.dlt, ws.gy, ws.ypred)
    assert np.all(U >= lo) and np.all(U <= hi)
    assert cost <= c0


@pytest.mark.parametrize("input_model", [False, True])
@pytest.mark.parametrize("at_limit", [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)])
def test_disturbance_update_equals_reference(rng, input_model, at_limit):
    for _ in range(40):
        b2, d_u = rng.normal(size=2), rng.normal(size=2)
        gain_inv, y_s, pred = rng.normal(size=(2, 2)), rng.normal(size=2), rng.normal(size=2)
        to_bias = rng.normal(size=(2, 2))
        b2_ref, bound, at = rng.normal(size=2), np.array([1.5, 0.8]), np.array(at_limit)
        u_last = rng.uniform(-1.6, 1.6, size=2)
        d_u = np.clip(d_u, -bound, bound)
        b_ref, d_ref = R.disturbance_update_ref(b2, d_u, gain_inv, to_bias, y_s, pred, 0.3,
                                                input_model, at, b2_ref, bound, u_last)
        b_old, d_old = b2.copy(), d_u.copy()
        K.disturbance_update(b2, d_u, gain_inv, to_bias, y_s, pred, 0.3, input_model, at,
                             b2_ref, bound, u_last)
        np.testing.assert_allclose(b2, b_ref, atol=1e-14)
        np.testing.assert_allclose(d_u, d_ref, atol=1e-15)
        # anti-windup: a channel at its limit never grows; the offset stays within its bound
        for c in range(2):
            if at[c]:
                assert abs(d_u[c]) <= abs(d_old[c]) + 1e-15
                assert abs(b2[c] - b2_ref[c]) <= abs(b_old[c] - b2_ref[c]) + 1e-15
        assert np.all(np.abs(d_u) <= bound)
        if input_model:
            # the network's input goes no further beyond its box than it was
            out_new = np.maximum(np.abs(u_last + d_u) - 1.0, 0.0)
            out_old = np.maximum(np.abs(u_last + d_old) - 1.0, 0.0)
            assert np.all(out_new <= out_old + 1e-15)


def test_the_correction_the_offset_cannot_take_goes_into_the_output_bias():
    """With the network's input at or beyond the edge of its box, the part of the correction
    the offset cannot take goes into the output bias through the static gain ``G``: ``G d + b2``
    moves by exactly ``g e`` whatever the split (nothing of the error is dropped), and the
    network's input goes no further out."""
    gain = np.array([[2.0, 0.6], [0.5, 1.8]])
    e = np.array([0.05, -0.02])
    for u_last in (np.array([0.2, -0.3]), np.array([0.99, -0.99]), np.array([1.3, 0.0])):
        b2, d_u = np.zeros(2), np.zeros(2)
        K.disturbance_update(b2, d_u, np.linalg.inv(gain), gain, e, np.zeros(2), 0.3, True,
                             np.zeros(2), np.zeros(2), np.full(2, 2.0), u_last)
        np.testing.assert_allclose(gain @ d_u + b2, 0.3 * e, atol=1e-15)
        assert np.all(np.abs(u_last + d_u) <= np.maximum(np.abs(u_last), 1.0) + 1e-15)


@pytest.mark.parametrize("shape", [dict(), dict(n_fix=1), dict(edge=0.5),
                                   dict(n_y=3, n_u=1, p=5, m=3)])
@pytest.mark.parametrize("eta", [0.05, 5.0])
def test_line_search_gradient_descent_equals_reference(rng, shape, eta):
    pb, ws = problem(rng, **shape)
    lo, hi = -np.ones(2), np.ones(2)
    common = (pb["target"], pb["weight"], pb["lam"], pb["u_prev"], lo, hi)
    U = pb["U"].copy()
    cost, it = K.solve_gd_armijo(*args(pb, U), *common, 40, eta, 0.0, 20, 1e-4, ws.grad,
                                 ws.trial, ws.x, ws.hid, ws.dlt, ws.gy, ws.ypred)
    U_ref, c_ref, it_ref = R.solve_gd_armijo_ref(*args(pb), *common, 40, eta, 0.0, 20, 1e-4)
    np.testing.assert_allclose(U, U_ref, atol=1e-10)
    assert cost == pytest.approx(c_ref, rel=1e-10)
    assert it == it_ref
    y_ref, _, _ = R.rollout_ref(*args(pb, U), pb["target"].shape[0])
    np.testing.assert_allclose(ws.ypred, y_ref, atol=1e-12)  # the rollout of the returned plan


@settings(max_examples=examples(50), deadline=None)
@given(seed=st.integers(0, 10_000), eta=st.floats(0.01, 100.0))
def test_line_search_never_lets_the_cost_rise_where_a_fixed_step_may(seed, eta):
    """Whatever the step: the fixed step of (6) diverges where the curvature exceeds 2 / eta;
    the backtracked step never raises the cost."""
    rng = np.random.default_rng(seed)
    pb, ws = problem(rng)
    lo, hi = -2 * np.ones(2), 2 * np.ones(2)
    common = (pb["target"], pb["weight"], pb["lam"], pb["u_prev"], lo, hi)
    c0 = R.cost_ref(*args(pb), pb["target"], pb["weight"], pb["lam"], pb["u_prev"])
    U = pb["U"].copy()
    cost, _ = K.solve_gd_armijo(*args(pb, U), *common, 30, eta, 0.0, 20, 1e-4, ws.grad,
                                ws.trial, ws.x, ws.hid, ws.dlt, ws.gy, ws.ypred)
    assert np.isfinite(cost) and cost <= c0 + 1e-12
    assert np.all(U >= lo) and np.all(U <= hi)


# ------------------------------------------------------------------- the true force in the cost
def test_true_force_recovers_a_piecewise_constant_force_behind_a_first_order_filter(rng):
    """The reading of a first-order filter (time constant tau, period T) of a force held over
    each period is y(j+1) = a y(j) + (1 - a) f(j), a = exp(-T / tau): the kernel gives f back."""
    a_f = float(np.exp(-0.01 / 0.02))
    f = rng.uniform(-1, 1, (9, 2))
    y = np.zeros((10, 2))
    y[0] = rng.uniform(-1, 1, 2)
    for j in range(9):
        y[j + 1] = a_f * y[j] + (1.0 - a_f) * f[j]
    out = np.zeros((9, 2))
    K.true_force(y[1:], y[0], a_f, out)
    np.testing.assert_allclose(out, f, atol=1e-12)
    ref, _ = R.true_force_ref(y[1:], y[0], a_f)
    np.testing.assert_allclose(ref, f, atol=1e-12)


@settings(max_examples=examples(40), deadline=None)
@given(seed=st.integers(0, 2**31 - 1), shape=st.sampled_from(SHAPES[:3] + SHAPES[5:]),
       omega=st.sampled_from([0.0, 0.5]), a_f=st.floats(0.0, 0.95),
       w_f=st.sampled_from([0.0, 0.3, 2.0]), rho=st.sampled_from([0.0, 1.0, 30.0]),
       band=st.floats(0.0, 0.5))
def test_true_force_solver_equals_reference(seed, shape, omega, a_f, w_f, rho, band):
    """solve_gn_true_force equals its numpy reference (the residuals stacked) on random problems,
    with and without the late scenario, to 1e-9."""
    rng = np.random.default_rng(seed)
    pb, ws = problem(rng, **shape)
    u_hist_b, u_fix_b, n_fix_b = late_scenario(rng, pb)
    lo, hi = -np.ones(2), np.ones(2)
    common = (pb["target"], pb["weight"], pb["lam"], pb["u_prev"], lo, hi)
    band_s, floor_s = np.full(2, band), np.array([0.02, 0.05])
    U = pb["U"].copy()
    cost, it = K.solve_gn_true_force(
        *args(pb, U), *common, 10, 1e-3, 1e-12, ws.x, ws.hid, ws.dlt, ws.ypred, ws.sens, ws.dx,
        ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step, ws.trial, u_hist_b, u_fix_b, n_fix_b, omega,
        ws.x_late, ws.hid_late, ws.dlt_late, ws.ypred_late, ws.sens_late, a_f, w_f, rho, 0.1,
        band_s, floor_s, ws.force, ws.os_sign, ws.os_eps, ws.dforce)
    U_ref, c_ref, it_ref = R.solve_gn_ref(*args(pb), *common, 10, 1e-3, 1e-12,
                                          late=(u_hist_b, u_fix_b, n_fix_b, omega),
                                          true_force=(a_f, w_f, rho, 0.1, band_s, floor_s))
    np.testing.assert_allclose(U, U_ref, atol=1e-9)
    assert cost == pytest.approx(c_ref, rel=1e-9, abs=1e-12)
    assert it == it_ref


@pytest.mark.parametrize("shape", SHAPES[:3] + SHAPES[5:])
def test_true_force_gauss_newton_gradient_equals_central_differences(rng, shape):
    """The true-force rows' J'r is half the gradient of their cost (the Jacobian rows
    (sens[j] - a sens[j-1]) / (1 - a)), the overshoot bound active on some rows."""
    pb, ws = problem(rng, **shape)
    a_f, w_f, rho = 0.6, 0.7, 5.0
    band_s, floor_s = np.zeros(2), np.full(2, 0.01)
    terms = (a_f, w_f, rho, 0.1, band_s, floor_s)
    K.jacobian(*args(pb), ws.x, ws.hid, ws.dlt, ws.ypred, ws.sens, ws.dx, ws.a)
    y0 = pb["y_hist"][0]
    K.overshoot_directions(pb["target"], y0, 0.1, band_s, floor_s, ws.os_sign, ws.os_eps)
    K.true_force(ws.ypred, y0, a_f, ws.force)
    ws.jtr[:] = 0.0
    ws.jtj[:] = 0.0
    K._add_true_force_normal(pb["target"], pb["weight"], a_f, w_f, rho, ws.os_sign, ws.os_eps,
                             ws.force, ws.sens, ws.dforce, ws.jtj, ws.jtr)
    horizon = pb["target"].shape[0]

    def cost(U):
        y, _, _ = R.rollout_ref(*args(pb, U), horizon)
        return R.true_force_cost_ref(pb["target"], pb["weight"], y, y0, terms)

    h = 1e-6
    fd = np.zeros(pb["U"].size)
    for q in range(pb["U"].size):
        e = np.zeros(pb["U"].size)
        e[q] = h
        fd[q] = (cost(pb["U"] + e.reshape(-1, 2)) - cost(pb["U"] - e.reshape(-1, 2))) / (2 * h)
    np.testing.assert_allclose(2.0 * ws.jtr, fd, rtol=1e-5, atol=1e-6)
    assert K.true_force_cost(pb["target"], pb["weight"], ws.ypred, y0, a_f, w_f, rho,
                             ws.os_sign, ws.os_eps, ws.force) == pytest.approx(cost(pb["U"]),
                                                                              rel=1e-12)


def test_true_force_terms_off_are_the_two_delay_solver_bit_for_bit(rng):
    pb, ws = problem(rng)
    u_hist_b, u_fix_b, n_fix_b = late_scenario(rng, pb)
    lo, hi = -np.ones(2), np.ones(2)
    common = (pb["target"], pb["weight"], pb["lam"], pb["u_prev"], lo, hi)
    U1, U2 = pb["U"].copy(), pb["U"].copy()
    out1 = K.solve_gn_two_delays(
        *args(pb, U1), *common, 10, 1e-3, 1e-12, ws.x, ws.hid, ws.dlt, ws.ypred, ws.sens, ws.dx,
        ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step, ws.trial, u_hist_b, u_fix_b, n_fix_b, 0.5,
        ws.x_late, ws.hid_late, ws.dlt_late, ws.ypred_late, ws.sens_late)
    ws.force[:] = 7.0
    out2 = K.solve_gn_true_force(
        *args(pb, U2), *common, 10, 1e-3, 1e-12, ws.x, ws.hid, ws.dlt, ws.ypred, ws.sens, ws.dx,
        ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step, ws.trial, u_hist_b, u_fix_b, n_fix_b, 0.5,
        ws.x_late, ws.hid_late, ws.dlt_late, ws.ypred_late, ws.sens_late, 0.6, 0.0, 0.0, 0.1,
        lo, lo, ws.force, ws.os_sign, ws.os_eps, ws.dforce)
    assert out1 == out2
    np.testing.assert_array_equal(U1, U2)
    assert np.all(ws.force == 7.0)
