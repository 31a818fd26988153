"""The gradient-descent optimum equals CasADi + IPOPT's on the same NN-MPC problems."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.control import kernels as K
from flexmpc.control import kernels_ref as R
from flexmpc.control.nnmpc import NNMPCConfig, gd_step_size, settled_history
from flexmpc.narx import NarxWeights

casadi = pytest.importorskip("casadi")


def ipopt_cost(w: NarxWeights, y_hist, u_hist, U0, target, lam, u_prev, lo, hi) -> float:
    """Cost (4) minimised by IPOPT over the box, from the same start."""
    m = U0.shape[0]
    U = casadi.SX.sym("U", m, 2)
    ys = [casadi.DM(y_hist[i]).T for i in range(y_hist.shape[0])]  # most recent first
    us = [casadi.DM(u_hist[i]).T for i in range(u_hist.shape[0])]
    future = [U[min(j, m - 1), :] for j in range(target.shape[0])]
    w1, b1, w2, b2 = (casadi.DM(a) for a in (w.w1, w.b1, w.w2, w.b2))
    cost = 0
    hist_y, hist_u = list(ys), list(us)
    for j in range(target.shape[0]):
        hist_u = [future[j]] + hist_u
        feats = casadi.horzcat(*hist_y[: w.n_y], *hist_u[: w.n_u]).T
        y = (w2 @ casadi.tanh(w1 @ feats + b1) + b2).T
        cost += casadi.sumsqr(casadi.DM(target[j]).T - y)
        hist_y = [y] + hist_y
    prev = casadi.DM(u_prev).T
    for j in range(m):
        cost += lam * casadi.sumsqr(U[j, :] - prev)
        prev = U[j, :]
    solver = casadi.nlpsol("s", "ipopt", {"x": casadi.vec(U), "f": cost},
                           {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-12,
                            "ipopt.sb": "yes"})
    lbx = np.repeat(lo, m)  # vec is column-major: all U[:, 0], then all U[:, 1]
    ubx = np.repeat(hi, m)
    sol = solver(x0=U0.T.ravel(), lbx=lbx, ubx=ubx)
    assert solver.stats()["success"], solver.stats()["return_status"]
    f = casadi.Function("f", [casadi.vec(U)], [cost])
    return float(sol["f"]), f


def random_problems(w: NarxWeights, n: int, seed: int):
    """Problems around the model's own steady states: a command drawn in the scaled box, the
    settled output history plus noise, a target up to 2 N away; Algorithm 1's start."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        u_s = rng.uniform(-1, 1, 2)
        y_hist = settled_history(w, u_s) + rng.normal(0.0, 0.05, (w.n_y, 2))
        u_hist = np.tile(u_s, (w.n_u, 1))
        target = np.tile(y_hist[0] + rng.uniform(-0.5, 0.5, 2), (7, 1))
        yield y_hist, u_hist, target, u_s.copy()


def test_gd_and_gn_reach_the_ipopt_optimum_on_100_random_problems(model):
    w = NarxWeights.from_model(model)
    cfg = NNMPCConfig()
    eta = gd_step_size(w, cfg)
    p, m, lam = 7, 2, cfg.move_weight
    lo, hi = w.scale_u(np.array([0.0, -3.0])), w.scale_u(np.array([7.0, 4.0]))
    ws = K.Workspace(w.hidden, w.n_y, w.n_u, p, m)
    excess_gd, excess_gn = [], []
    for y_hist, u_hist, target, u_prev in random_problems(w, 100, seed=7):
        U0 = np.tile(u_prev, (m, 1))
        common = (target, np.ones((p, 2)), lam, u_prev, lo, hi)
        U = U0.copy()
        gd, _ = K.solve_gd(w.w1, w.b1, w.w2, w.b2, y_hist, u_hist, u_hist[:1], 0, np.inf, U,
                           *common, 20000, eta, 1e-12, ws.grad, ws.x, ws.hid, ws.dlt, ws.gy,
                           ws.ypred)
        U = U0.copy()
        gn, _ = K.solve_gn(w.w1, w.b1, w.w2, w.b2, y_hist, u_hist, u_hist[:1], 0, np.inf, U,
                           *common, 50, 1e-3, 1e-12, ws.x, ws.hid, ws.dlt, ws.ypred, ws.sens,
                           ws.dx, ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step, ws.trial)
        ip, _ = ipopt_cost(w, y_hist, u_hist, U0, target, lam, u_prev, lo, hi)
        excess_gd.append((gd - ip) / max(ip, 1e-12))
        excess_gn.append((gn - ip) / max(ip, 1e-12))
    assert max(excess_gd) <= 1e-3, f"GD above IPOPT by {max(excess_gd):.2e} (relative)"
    assert max(excess_gn) <= 1e-3, f"Gauss-Newton above IPOPT by {max(excess_gn):.2e} (relative)"


def test_casadi_formulation_is_the_kernel_cost(model):
    w = NarxWeights.from_model(model)
    lo, hi = -np.ones(2), np.ones(2)
    for y_hist, u_hist, target, u_prev in random_problems(w, 3, seed=1):
        U = np.tile(u_prev, (2, 1)) + 0.1
        _, f = ipopt_cost(w, y_hist, u_hist, U, target, 0.1, u_prev, lo, hi)
        ref = R.cost_ref(w.w1, w.b1, w.w2, w.b2, y_hist, u_hist, u_hist[:1], 0, np.inf, U, target,
                         np.ones((7, 2)), 0.1, u_prev)
        assert float(f(U.T.ravel())) == pytest.approx(ref, rel=1e-12)
