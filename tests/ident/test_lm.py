"""Levenberg-Marquardt: behaviour on known problems and the cross-check against MINPACK."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from flexmpc.errors import InputError
from flexmpc.ident import network as nw
from flexmpc.ident.features import lagged_features
from flexmpc.ident.lm import levenberg_marquardt, normal_equations_from_jacobian
from flexmpc.ident.scaling import MinMaxScaler


def _rosenbrock():
    def res(th):
        return np.array([10.0 * (th[1] - th[0] ** 2), 1.0 - th[0]])

    def res_jac(th):
        return res(th), np.array([[-20.0 * th[0], 10.0], [-1.0, 0.0]])

    return res, res_jac


def test_lm_solves_rosenbrock():
    res, res_jac = _rosenbrock()
    out = levenberg_marquardt(
        normal_equations_from_jacobian(res_jac), res, np.array([-1.2, 1.0]), max_iter=200
    )
    np.testing.assert_allclose(out.theta, [1.0, 1.0], atol=1e-6)
    assert out.cost < 1e-12
    costs = [h[0] for h in out.history]
    assert all(b <= a for a, b in zip(costs, costs[1:], strict=False)), "cost must never rise"


def test_lm_early_stopping_returns_the_best_validation_point():
    # a linear fit whose validation cost is minimal away from the training optimum
    a = np.array([[1.0], [2.0], [3.0]])
    b = np.array([1.0, 2.0, 3.0])

    def res_jac(th):
        return a @ th - b, a

    def res(th):
        return a @ th - b

    vals = []

    def val(th):
        v = float((th[0] - 0.5) ** 2)
        vals.append((v, th.copy()))
        return v

    out = levenberg_marquardt(
        normal_equations_from_jacobian(res_jac), res, np.array([0.0]), val_cost=val,
        max_iter=50, mu_init=50.0, max_fail=3,
    )
    assert out.stop_reason == "val_fail"
    best_v, best_th = min(vals, key=lambda t: t[0])
    assert out.val_cost == pytest.approx(best_v)
    np.testing.assert_allclose(out.theta, best_th)


def test_lm_refuses_bad_arguments():
    res, res_jac = _rosenbrock()
    ne = normal_equations_from_jacobian(res_jac)
    with pytest.raises(InputError, match="theta0"):
        levenberg_marquardt(ne, res, np.array([np.nan, 1.0]))
    with pytest.raises(InputError, match="max_iter"):
        levenberg_marquardt(ne, res, np.array([0.0, 1.0]), max_iter=-1)
    with pytest.raises(InputError, match="mu_inc"):
        levenberg_marquardt(ne, res, np.array([0.0, 1.0]), mu_inc=0.5)


@pytest.mark.parametrize("gram_dtype", [np.float64, np.float32])
@pytest.mark.parametrize("seed", [2, 3])
def test_lm_matches_minpack_on_a_small_narx_problem(twin_record, seed, gram_dtype):
    """Same data, same initial weights: the final training cost is within 1 % of scipy's
    MINPACK ``least_squares(method="lm")``, or lower."""
    u, y = twin_record.u[:400], twin_record.y[:400]
    sc = MinMaxScaler().fit(u, y)
    x = lagged_features(sc.scale_u(u), sc.scale_y(y), 2, 2)
    t = sc.scale_y(y)[2:]
    hidden = 2
    theta0 = nw.init_weights(hidden, 8, np.random.default_rng(seed))

    def res(th):
        return (nw.forward(nw.unpack(th, hidden, 8), x)[0] - t).ravel()

    def jac(th):
        return nw.jacobian_weights(nw.unpack(th, hidden, 8), x).reshape(-1, th.size)

    ref = least_squares(res, theta0, jac=jac, method="lm", max_nfev=3000)
    ours = levenberg_marquardt(
        lambda th: nw.normal_equations(nw.unpack(th, hidden, 8), x, t, gram_dtype=gram_dtype),
        res, theta0,
        max_iter=3000, min_grad=1e-10,
    )
    ref_cost = 2.0 * ref.cost  # scipy's cost is half the sum of squares
    assert ours.cost <= 1.01 * ref_cost, (ours.cost, ref_cost)
