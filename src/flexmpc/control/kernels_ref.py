"""Plain-numpy references of the kernels in :mod:`flexmpc.control.kernels`.

Same arguments and conventions (see that module), written with array operations for clarity
rather than speed; they allocate freely and return their results instead of filling buffers.
"""

from __future__ import annotations

import numpy as np

from flexmpc.narx.rollout import input_sequence, network_ref
from flexmpc.narx.rollout import rollout_ref as _narx_rollout_ref

__all__ = [
    "input_sequence",
    "rollout_ref",
    "cost_ref",
    "cost_grad_ref",
    "jacobian_ref",
    "solve_gd_ref",
    "solve_gd_armijo_ref",
    "solve_gn_ref",
    "two_delay_cost_ref",
    "true_force_ref",
    "overshoot_directions_ref",
    "true_force_cost_ref",
    "solve_gd_al_ref",
    "solve_minmax_gd_ref",
    "online_weight_step_ref",
    "disturbance_update_ref",
]


def cost_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam, u_prev):
    """Cost (4) in the kernels' weighted form."""
    y, _, _ = rollout_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target.shape[0])
    du = np.diff(np.vstack([u_prev, U]), axis=0)
    return float(np.sum(weight * (target - y) ** 2) + lam * np.sum(du**2))


def rollout_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, horizon):
    """:func:`flexmpc.narx.rollout_ref` in the kernels' argument order (``edge`` before ``U``):
    predictions (horizon, 2), features, ``tanh`` at the clipped features."""
    return _narx_rollout_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, U, horizon, edge)


def jacobian_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, horizon):
    """``d y(k+1+j) / d vec(U)``, shape (horizon, 2, 2M), by forward-mode chain rule (with the
    first-order extension beyond ``[-edge, edge]``)."""
    n_y, n_u = y_hist.shape[0], u_hist.shape[0]
    m_h = U.shape[0]
    _, feats, _ = rollout_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, horizon)
    sens = np.zeros((horizon, 2, 2 * m_h))
    for j in range(horizon):
        blocks = []
        for lag in range(1, n_y + 1):
            idx = j - lag
            blocks.append(sens[idx] if idx >= 0 else np.zeros((2, 2 * m_h)))
        for lag in range(1, n_u + 1):
            i = j + 1 - lag
            b = np.zeros((2, 2 * m_h))
            if i >= n_fix:
                m = min(i - n_fix, m_h - 1)
                b[:, 2 * m : 2 * m + 2] = np.eye(2)
            blocks.append(b)
        dx = np.vstack(blocks)
        _, t, delta, inside = network_ref(w1, b1, w2, b2, feats[j], edge)
        g = 1.0 - t**2
        # d unit / d x: g (1 - 2 t delta) w1 on the features inside the box, g w1 beyond it
        local = np.where(inside[None, :], (g * (1.0 - 2.0 * t * delta))[:, None] * w1,
                         g[:, None] * w1)
        sens[j] = w2 @ (local @ dx)
    return sens


def cost_grad_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam,
                  u_prev):
    """Cost (4) and dJ/dU (M, 2), via the chain rule through the sensitivities."""
    horizon = target.shape[0]
    y, _, _ = rollout_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, horizon)
    sens = jacobian_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, horizon)
    e = target - y
    g = -2.0 * np.einsum("jc,jcq->q", weight * e, sens).reshape(-1, 2)
    du = np.diff(np.vstack([u_prev, U]), axis=0)
    g += 2.0 * lam * du
    g[:-1] -= 2.0 * lam * du[1:]
    cost = float(np.sum(weight * e**2) + lam * np.sum(du**2))
    return cost, g


def solve_gd_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U0, target, weight, lam,
                 u_prev,
                 u_lo, u_hi, n_iter, eta, tol):
    """Projected gradient descent; returns ``(U, cost, iterations)``."""
    U = np.clip(np.array(U0, dtype=float), u_lo, u_hi)
    it = n_iter
    for n in range(n_iter):
        _, g = cost_grad_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                             lam, u_prev)
        new = np.clip(U - eta * g, u_lo, u_hi)
        moved = np.max(np.abs(new - U))
        U = new
        if moved < tol:
            it = n + 1
            break
    cost = cost_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam,
                    u_prev)
    return U, cost, it


def solve_gd_armijo_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U0, target, weight,
                        lam, u_prev, u_lo, u_hi, n_iter, eta, tol, max_backtracks, sigma):
    """Projected gradient descent with a backtracking (Armijo) line search; returns
    ``(U, cost, iterations)`` (see the compiled kernel)."""
    args = (w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge)
    rest = (target, weight, lam, u_prev)
    U = np.clip(np.array(U0, dtype=float), u_lo, u_hi)
    cost, g = cost_grad_ref(*args, U, *rest)
    it = 0
    while it < n_iter:
        step, accepted = eta, False
        for _ in range(max_backtracks + 1):
            trial = np.clip(U - step * g, u_lo, u_hi)
            new = cost_ref(*args, trial, *rest)
            if new <= cost - sigma * float(np.sum(g * (U - trial))):
                accepted = True
                break
            step *= 0.5
        if not accepted:
            break
        moved = float(np.max(np.abs(trial - U)))
        U = trial
        it += 1
        cost, g = cost_grad_ref(*args, U, *rest)
        if moved < tol:
            break
    return U, cost_ref(*args, U, *rest), it


def two_delay_cost_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                       lam, u_prev, late=None):
    """Cost (4), plus ``omega`` times the late scenario's tracking rows where ``late`` is
    ``(u_hist_late, u_fix_late, n_fix_late, omega)`` (see ``solve_gn_two_delays``)."""
    cost = cost_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam,
                    u_prev)
    if late is None or late[3] <= 0.0:
        return cost
    u_hist_b, u_fix_b, n_fix_b, omega = late
    y, _, _ = rollout_ref(w1, b1, w2, b2, y_hist, u_hist_b, u_fix_b, n_fix_b, edge, U,
                          target.shape[0])
    return cost + omega * float(np.sum(weight * (target - y) ** 2))


def true_force_ref(ypred, y0, a_f):
    """The force behind the sensor's first-order filter (H, 2): ``(y(k+1+j) - a_f y(k+j)) /
    (1 - a_f)`` with ``y(k) = y0``; and its matrix ``F`` (H, H) with ``force = F @ ypred +
    g y0``, returned as ``(force, F)``."""
    horizon = ypred.shape[0]
    mat = (np.eye(horizon) - a_f * np.eye(horizon, k=-1)) / (1.0 - a_f)
    prev = np.vstack([np.asarray(y0, dtype=float)[None, :], ypred[:-1]])
    return (ypred - a_f * prev) / (1.0 - a_f), mat


def overshoot_directions_ref(target, y0, share, band_s, floor_s):
    """``(sign, eps)`` (H, 2) of the overshoot bound (see ``kernels.overshoot_directions``)."""
    d = target - np.asarray(y0)[None, :]
    on = np.abs(d) > np.asarray(band_s)[None, :]
    sign = np.where(on, np.sign(d), 0.0)
    eps = np.where(on, np.maximum(share * np.abs(d), np.asarray(floor_s)[None, :]), 0.0)
    return sign, eps


def true_force_cost_ref(target, weight, ypred, y0, terms):
    """The true-force terms of the cost for ``terms = (a_f, w_f, rho, share, band_s,
    floor_s)``; the bound's directions from ``target`` and ``y0``."""
    a_f, w_f, rho, share, band_s, floor_s = terms
    f, _ = true_force_ref(ypred, y0, a_f)
    sign, eps = overshoot_directions_ref(target, y0, share, band_s, floor_s)
    over = np.maximum(0.0, sign * (f - target) - eps) * (sign != 0)
    return float(w_f * np.sum(weight * (target - f) ** 2) + rho * np.sum(over**2))


def solve_gn_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U0, target, weight, lam,
                 u_prev,
                 u_lo, u_hi, n_iter, mu0, tol, late=None, true_force=None):
    """Projected Levenberg-Marquardt with ``numpy.linalg.solve``; returns ``(U, cost, iters)``.

    ``late``: ``None``, or ``(u_hist_late, u_fix_late, n_fix_late, omega)``, the late
    scenario of ``solve_gn_two_delays``, its residual rows stacked below the nominal ones.
    ``true_force``: ``None``, or ``(a_f, w_f, rho, share, band_s, floor_s)``, the true-force
    rows of ``solve_gn_true_force`` on the nominal scenario: the force ``F y + g y(k)`` and
    its Jacobian ``F S``, stacked as residuals."""
    U = np.clip(np.array(U0, dtype=float), u_lo, u_hi)
    m_h = U.shape[0]
    horizon = target.shape[0]
    d_mat = np.eye(2 * m_h) - np.eye(2 * m_h, k=-2)  # vec(dU) = D vec(U) - [u_prev, 0...]
    args = (w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge)
    scenarios = [((u_hist, u_fix, n_fix), 1.0)]
    if late is not None and late[3] > 0.0:
        scenarios.append((tuple(late[:3]), float(late[3])))

    tf_on = true_force is not None and (true_force[1] > 0.0 or true_force[2] > 0.0)

    def total(plan):
        cost = two_delay_cost_ref(*args, plan, target, weight, lam, u_prev, late)
        if tf_on:
            y, _, _ = rollout_ref(*args, plan, horizon)
            cost += true_force_cost_ref(target, weight, y, y_hist[0], true_force)
        return cost

    cost = total(U)
    mu = mu0
    it = 0
    while it < n_iter:
        it += 1
        du = np.diff(np.vstack([u_prev, U]), axis=0).ravel()
        jtr = lam * d_mat.T @ du
        jtj = lam * d_mat.T @ d_mat
        for number, ((uh, uf, nf), scale) in enumerate(scenarios):
            sc_args = (w1, b1, w2, b2, y_hist, uh, uf, nf, edge)
            y, _, _ = rollout_ref(*sc_args, U, horizon)
            sens = jacobian_ref(*sc_args, U, horizon).reshape(2 * horizon, 2 * m_h)
            wv = scale * weight.ravel()
            ev = (target - y).ravel()
            jtr = jtr - sens.T @ (wv * ev)
            jtj = jtj + sens.T @ (wv[:, None] * sens)
            if tf_on and number == 0:  # the nominal scenario's true-force rows
                a_f, w_f, rho, share, band_s, floor_s = true_force
                f, f_mat = true_force_ref(y, y_hist[0], a_f)
                s3 = sens.reshape(horizon, 2, 2 * m_h)
                dforce = np.einsum("ij,jcq->icq", f_mat, s3).reshape(2 * horizon, 2 * m_h)
                wf = w_f * weight.ravel()
                jtr = jtr - dforce.T @ (wf * (target - f).ravel())
                jtj = jtj + dforce.T @ (wf[:, None] * dforce)
                sign, eps = overshoot_directions_ref(target, y_hist[0], share, band_s, floor_s)
                over = (sign * (f - target) - eps).ravel()
                act = (sign.ravel() != 0) & (over > 0)
                jo = sign.ravel()[act, None] * dforce[act]
                jtr = jtr + rho * jo.T @ over[act]
                jtj = jtj + rho * jo.T @ jo
        accepted, moved = False, 0.0
        # The damping schedule of solve_gn (kernels.py), written again on purpose: the reference
        # is a second implementation, held equal by test_kernels.py::test_solvers_equal_reference.
        for _ in range(8):
            damped = jtj + mu * np.diag(1.0 + np.diag(jtj))
            try:
                step = np.linalg.solve(damped, jtr)
            except np.linalg.LinAlgError:
                mu *= 10.0
                continue
            trial = np.clip(U - step.reshape(m_h, 2), u_lo, u_hi)
            moved = float(np.max(np.abs(trial - U)))
            new = total(trial)
            if new <= cost:
                U, cost = trial, new
                mu = max(mu * 0.3, 1e-9)
                accepted = True
                break
            mu *= 10.0
        if not accepted or moved < tol:
            break
    return U, total(U), it


def solve_gd_al_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U0, target, n_main, lam,
                    u_prev, u_lo, u_hi, n_outer, n_inner, eta, rho, lagr0, max_backtracks=0,
                    sigma=1e-4):
    """Augmented Lagrangian around :func:`solve_gd_ref` (or, with ``max_backtracks > 0``,
    :func:`solve_gd_armijo_ref`); returns ``(U, cost, resid, lagr)``."""
    U = np.array(U0, dtype=float)
    lagr = np.array(lagr0, dtype=float)
    horizon = target.shape[0]
    main = np.arange(horizon) < n_main
    weight = np.where(main[:, None], 1.0, 0.5 * rho) * np.ones((horizon, 2))
    args = (w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge)
    for _ in range(n_outer):
        t_al = np.where(main[:, None], target, target + lagr / rho)
        if max_backtracks > 0:
            U, _, _ = solve_gd_armijo_ref(*args, U, t_al, weight, lam, u_prev, u_lo, u_hi,
                                          n_inner, eta / (1.0 + rho), 0.0, max_backtracks, sigma)
        else:
            U, _, _ = solve_gd_ref(*args, U, t_al, weight, lam, u_prev, u_lo, u_hi, n_inner,
                                   eta / (1.0 + rho), 0.0)
        y, _, _ = rollout_ref(*args, U, horizon)
        lagr[~main] += rho * (target - y)[~main]
    y, _, _ = rollout_ref(*args, U, horizon)
    e = target - y
    du = np.diff(np.vstack([u_prev, U]), axis=0)
    cost = float(np.sum(e[main] ** 2) + lam * np.sum(du**2))
    resid = float(np.max(np.abs(e[~main]))) if np.any(~main) else 0.0
    return U, cost, resid, lagr


def solve_minmax_gd_ref(w1, b1, w2, b2_set, y_hist, u_hist, u_fix, n_fix, edge, U0, target, weight,
                        lam, u_prev, u_lo, u_hi, n_iter, eta):
    """Projected subgradient descent on the worst scenario; returns ``(U, worst cost)``."""
    args = (w1, b1, w2)
    rest = (y_hist, u_hist, u_fix, n_fix, edge)
    trial = np.clip(np.array(U0, dtype=float), u_lo, u_hi)
    best, best_u = np.inf, trial.copy()
    for it in range(n_iter + 1):
        results = [cost_grad_ref(*args, b, *rest, trial, target, weight, lam, u_prev)
                   for b in b2_set]
        costs = [c for c, _ in results]
        s = int(np.argmax(costs))
        if costs[s] < best:
            best, best_u = costs[s], trial.copy()
        if it == n_iter:
            break
        trial = np.clip(trial - eta / np.sqrt(1.0 + it / 10.0) * results[s][1], u_lo, u_hi)
    return best_u, best


def online_weight_step_ref(w1, b1, w2, b2, x_s, y_s, rate):
    """One gradient step of all weights on one sample; returns new (w1, b1, w2, b2, err^2)."""
    h = np.tanh(w1 @ x_s + b1)
    e = y_s - (w2 @ h + b2)
    g_hid = -2.0 * (w2.T @ e) * (1.0 - h**2)
    return (
        w1 - rate * np.outer(g_hid, x_s),
        b1 - rate * g_hid,
        w2 + rate * 2.0 * np.outer(e, h),
        b2 + rate * 2.0 * e,
        float(e @ e),
    )


def disturbance_update_ref(b2, d_u, gain_inv, offset_to_bias, y_s, pred_s, gain, input_model,
                           at_limit, b2_ref, d_bound, u_last_s):
    """New ``(b2, d_u)`` after Algorithm 1's update with anti-windup and the model's box (see
    the compiled kernel)."""
    e = np.asarray(y_s) - np.asarray(pred_s)
    at = np.asarray(at_limit) != 0
    b2, d_u = np.array(b2, dtype=float), np.array(d_u, dtype=float)
    b2_ref = np.asarray(b2_ref, dtype=float)
    if input_model:
        proposed = d_u + gain * (np.asarray(gain_inv) @ e)
        new = np.where(at & (np.abs(proposed) > np.abs(d_u)), d_u, proposed)
        new = np.clip(new, -np.asarray(d_bound), np.asarray(d_bound))
        u_last = np.asarray(u_last_s, dtype=float)
        new = np.clip(new, np.minimum(-1.0 - u_last, d_u), np.maximum(1.0 - u_last, d_u))
        bias = b2 + np.asarray(offset_to_bias) @ (proposed - new)
        keep = at & (np.abs(bias - b2_ref) > np.abs(b2 - b2_ref))
        return np.where(keep, b2, bias), new
    new = b2 + gain * e
    keep = at & (np.abs(new - b2_ref) > np.abs(b2 - b2_ref))
    return np.where(keep, b2, new), d_u
