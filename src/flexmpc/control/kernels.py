"""Compiled NN-MPC kernels (numba, ``cache=True``): rollout, cost, gradient, Jacobian, solvers.

Every function works in place on preallocated arrays (see :class:`Workspace`) and allocates
nothing per call.  :mod:`flexmpc.control.kernels_ref` holds a plain-numpy reference of each; the
tests hold the two equal.

Conventions (all arrays C-contiguous float64, scaled units):

* ``y_hist`` (n_y, 2): past outputs, most recent first: ``y(k), y(k-1), ...``.
* ``u_hist`` (n_u, 2): past inputs, most recent first: ``u(k-1), u(k-2), ...``.
* ``u_fix`` (max(n_fix, 1), 2): inputs ``u(k), ..., u(k+n_fix-1)`` already decided (``n_fix`` is
  the computational delay in periods, 0 or 1).
* ``U`` (M, 2): decision ``u(k+n_fix), ..., u(k+n_fix+M-1)``; later inputs hold ``U[M-1]``.
* ``target``, ``weight`` (H, 2): the cost is
  ``sum_j sum_c weight[j, c] (target[j, c] - y(k+1+j)_c)^2 + lam sum_m ||U[m] - U[m-1]||^2``
  with ``U[-1] = u_prev`` (the input before ``U[0]``).  Plain MPC: ``H = P``, ``weight = 1``,
  ``target = r``.  The augmented Lagrangian of a terminal equality constraint appends rows with
  ``weight = rho / 2`` and ``target = r + mu / rho``.
* Feature of step ``j``: ``[y lags 1..n_y, u lags 1..n_u]``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from flexmpc.narx.rollout import outside, rollout, rollout_steps
from flexmpc.narx.rollout import tanh as _tanh

__all__ = [
    "Workspace",
    "rollout",
    "cost_grad",
    "jacobian",
    "solve_gd",
    "solve_gd_armijo",
    "solve_gn",
    "solve_gn_two_delays",
    "solve_gn_true_force",
    "true_force",
    "overshoot_directions",
    "true_force_cost",
    "solve_gd_al",
    "solve_minmax_gd",
    "online_weight_step",
    "disturbance_update",
    "step_flags",
]


class Workspace:
    """Preallocated arrays of one controller's kernels.

    Parameters
    ----------
    hidden : int
    n_y, n_u : int
    horizon : int
        Prediction steps ``H`` (P, or P + N_c with a terminal constraint).
    control_horizon : int
        ``M``.
    """

    def __init__(self, hidden: int, n_y: int, n_u: int, horizon: int, control_horizon: int):
        n_in = 2 * (n_y + n_u)
        h, m = int(horizon), int(control_horizon)
        self.x = np.zeros((h, n_in))
        self.hid = np.zeros((h, hidden))
        self.dlt = np.zeros((h, hidden))
        self.gy = np.zeros((h, 2))
        self.ypred = np.zeros((h, 2))
        self.grad = np.zeros((m, 2))
        self.grad_best = np.zeros((m, 2))
        self.sens = np.zeros((h, 2, 2 * m))
        self.dx = np.zeros((n_in, 2 * m))
        self.a = np.zeros((hidden, 2 * m))
        self.jtj = np.zeros((2 * m, 2 * m))
        self.jtj_d = np.zeros((2 * m, 2 * m))
        self.jtr = np.zeros(2 * m)
        self.step = np.zeros(2 * m)
        self.trial = np.zeros((m, 2))
        self.lagr = np.zeros((h, 2))
        self.target_al = np.zeros((h, 2))
        # the late scenario's rollout (solve_gn_two_delays)
        self.x_late = np.zeros((h, n_in))
        self.hid_late = np.zeros((h, hidden))
        self.dlt_late = np.zeros((h, hidden))
        self.ypred_late = np.zeros((h, 2))
        self.sens_late = np.zeros((h, 2, 2 * m))
        self.weight_al = np.zeros((h, 2))
        # the true force behind the sensor and its overshoot bound (solve_gn_true_force)
        self.force = np.zeros((h, 2))
        self.os_sign = np.zeros((h, 2))
        self.os_eps = np.zeros((h, 2))
        self.dforce = np.zeros(2 * m)


@nb.njit(cache=True, inline="always")
def _decision_row(i, n_fix, m_h):
    """Row of ``U`` that input ``u(k+i)`` is (held at ``M - 1`` beyond the control horizon), or
    -1 where it is not a decision (``i < n_fix``: a past or already decided input)."""
    if i < n_fix:
        return -1
    m = i - n_fix
    return m_h - 1 if m > m_h - 1 else m


@nb.njit(cache=True, inline="always")
def _add_move_cost(cost, U, u_prev, lam):
    """``cost + lam sum_m ||U[m] - U[m-1]||^2`` (``U[-1] = u_prev``), added term by term."""
    for m in range(U.shape[0]):
        for c in range(2):
            prev = u_prev[c] if m == 0 else U[m - 1, c]
            d = U[m, c] - prev
            cost += lam * d * d
    return cost


@nb.njit(cache=True, inline="always")
def _cost_terms(target, weight, lam, u_prev, U, ypred, gy, grad):
    """Cost (4) of the predictions ``ypred``; ``gy`` (H, 2) receives dJ/dy and ``grad`` (M, 2)
    the gradient of the move penalty (the backpropagation then adds the tracking part)."""
    cost = 0.0
    for j in range(ypred.shape[0]):
        for c in range(2):
            e = target[j, c] - ypred[j, c]
            cost += weight[j, c] * e * e
            gy[j, c] = -2.0 * weight[j, c] * e
    for m in range(U.shape[0]):
        for c in range(2):
            prev = u_prev[c] if m == 0 else U[m - 1, c]
            d = U[m, c] - prev
            cost += lam * d * d
            grad[m, c] = 2.0 * lam * d
            if m > 0:
                grad[m - 1, c] -= 2.0 * lam * d
    return cost


@nb.njit(cache=True)
def cost_grad(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam,
              u_prev, grad, x, hid, dlt, gy, ypred):
    """Cost (4) of ``U`` and its gradient by backpropagation through the rollout.

    Returns the cost; ``grad`` (M, 2) receives dJ/dU, ``ypred`` (H, 2) the predictions.
    """
    rollout(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred)
    n_y = y_hist.shape[0]
    n_u = u_hist.shape[0]
    hn = w1.shape[0]
    horizon = ypred.shape[0]
    m_h = U.shape[0]
    cost = _cost_terms(target, weight, lam, u_prev, U, ypred, gy, grad)
    for j in range(horizon - 1, -1, -1):
        ext = outside(x, j, edge)
        for h in range(hn):
            s = w2[0, h] * gy[j, 0] + w2[1, h] * gy[j, 1]
            t = hid[j, h]
            d_out = s * (1.0 - t * t)
            # inside the box d(unit)/d(pre-activation) is (1 - t^2)(1 - 2 t delta); beyond it the
            # extension's slope (1 - t^2)
            d = d_out * (1.0 - 2.0 * t * dlt[j, h]) if ext else d_out
            for lag in range(1, n_y + 1):
                idx = j - lag
                if idx >= 0:
                    for c in range(2):
                        col = 2 * (lag - 1) + c
                        v = x[j, col]
                        dd = d_out if (v > edge or v < -edge) else d
                        gy[idx, c] += w1[h, col] * dd
            for lag in range(1, n_u + 1):
                m = _decision_row(j + 1 - lag, n_fix, m_h)
                if m >= 0:
                    for c in range(2):
                        col = 2 * (n_y + lag - 1) + c
                        v = x[j, col]
                        dd = d_out if (v > edge or v < -edge) else d
                        grad[m, c] += w1[h, col] * dd
    return cost


@nb.njit(cache=True)
def jacobian(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred, sens,
             dx, a):
    """Forward-mode sensitivities ``sens[j] = d y(k+1+j) / d vec(U)``, shape (H, 2, 2M).

    ``vec(U)`` is row-major: column ``2 m + c`` is ``U[m, c]``.  Also fills ``ypred``.
    """
    rollout(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred)
    n_y = y_hist.shape[0]
    n_u = u_hist.shape[0]
    hn = w1.shape[0]
    n_in = w1.shape[1]
    horizon = ypred.shape[0]
    m_h = U.shape[0]
    nc = 2 * m_h
    for j in range(horizon):
        for i in range(n_in):
            for q in range(nc):
                dx[i, q] = 0.0
        for lag in range(1, n_y + 1):
            idx = j - lag
            if idx >= 0:
                for c in range(2):
                    for q in range(nc):
                        dx[2 * (lag - 1) + c, q] = sens[idx, c, q]
        for lag in range(1, n_u + 1):
            m = _decision_row(j + 1 - lag, n_fix, m_h)
            if m >= 0:
                for c in range(2):
                    dx[2 * (n_y + lag - 1) + c, 2 * m + c] = 1.0
        ext = outside(x, j, edge)
        for h in range(hn):
            t = hid[j, h]
            g = 1.0 - t * t
            if ext:
                # first-order extension (see flexmpc.narx.rollout): slope g beyond the box,
                # g (1 - 2 t delta) inside it
                gi = g * (1.0 - 2.0 * t * dlt[j, h])
                for q in range(nc):
                    s_in = 0.0
                    s_out = 0.0
                    for i in range(n_in):
                        v = x[j, i]
                        if v > edge or v < -edge:
                            s_out += w1[h, i] * dx[i, q]
                        else:
                            s_in += w1[h, i] * dx[i, q]
                    a[h, q] = gi * s_in + g * s_out
            else:
                for q in range(nc):
                    s = 0.0
                    for i in range(n_in):
                        s += w1[h, i] * dx[i, q]
                    a[h, q] = g * s
        for c in range(2):
            for q in range(nc):
                s = 0.0
                for h in range(hn):
                    s += w2[c, h] * a[h, q]
                sens[j, c, q] = s


@nb.njit(cache=True, inline="always")
def _clip(U, u_lo, u_hi):
    for m in range(U.shape[0]):
        for c in range(2):
            if U[m, c] < u_lo[c]:
                U[m, c] = u_lo[c]
            elif U[m, c] > u_hi[c]:
                U[m, c] = u_hi[c]


@nb.njit(cache=True)
def solve_gd(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam,
             u_prev, u_lo, u_hi, n_iter, eta, tol, grad, x, hid, dlt, gy, ypred):
    """Projected gradient descent (5)-(6): ``U <- clip(U - eta dJ/dU)``, ``n_iter`` times.

    Stops early when the projected step is below ``tol`` (0: never).  ``U`` is updated in place;
    ``ypred``, ``x`` and ``hid`` hold the rollout of the final ``U`` (``grad`` and ``gy`` are
    scratch).  The plan starts projected onto the box, so every plan returned lies in it.
    Returns ``(cost, iterations)``.

    The rollout and cost are those of :func:`cost_grad`, inlined
    (:func:`~flexmpc.narx.rollout.rollout_steps`: a call costs a reference count per array
    argument per call, which doubled the time of this, the default step of ``adaptive-gd``).
    The backpropagation is its own: it sums over the hidden units before accumulating, which
    changes only the rounding.  ``tests/control/test_kernels.py`` holds it equal to the
    reference inside and beyond the box.  The exported C step (:mod:`flexmpc.codegen`) does the
    same operations in the same order.
    """
    n_y = y_hist.shape[0]
    n_u = u_hist.shape[0]
    hn = w1.shape[0]
    horizon = ypred.shape[0]
    m_h = U.shape[0]
    it = 0
    stop = False
    cost = 0.0
    _clip(U, u_lo, u_hi)
    for sweep in range(n_iter + 1):
        # rollout (7) of the current U, cost (4) and its gradient
        rollout_steps(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred)
        cost = _cost_terms(target, weight, lam, u_prev, U, ypred, gy, grad)
        if sweep == n_iter or stop:
            break
        # backpropagation; hid[j] becomes dJ/d(pre-activation) once step j is done with it,
        # and each feature's sum over the hidden units is formed before it is added (a short
        # chain of additions into grad instead of one through every step and unit).  The sum
        # is written out twice on purpose, for the output lags (into gy) and the inputs (into
        # grad): an inlined helper for it made this step 20 to 70 % slower (measured).
        for j in range(horizon - 1, -1, -1):
            g0 = gy[j, 0]
            g1 = gy[j, 1]
            ext = outside(x, j, edge)
            if ext:
                # beyond the box: hid[j] becomes the multiplier of the features inside it,
                # (1 - t^2)(1 - 2 t delta), dlt[j] that of the features beyond it, (1 - t^2)
                for h in range(hn):
                    t = hid[j, h]
                    gh = (w2[0, h] * g0 + w2[1, h] * g1) * (1.0 - t * t)
                    hid[j, h] = gh * (1.0 - 2.0 * t * dlt[j, h])
                    dlt[j, h] = gh
            else:
                for h in range(hn):
                    t = hid[j, h]
                    hid[j, h] = (w2[0, h] * g0 + w2[1, h] * g1) * (1.0 - t * t)
            for lag in range(1, n_y + 1):
                idx = j - lag
                if idx >= 0:
                    for c in range(2):
                        col = 2 * (lag - 1) + c
                        s = 0.0
                        v = x[j, col]
                        if ext and (v > edge or v < -edge):
                            for h in range(hn):
                                s += w1[h, col] * dlt[j, h]
                        else:
                            for h in range(hn):
                                s += w1[h, col] * hid[j, h]
                        gy[idx, c] += s
            for lag in range(1, n_u + 1):
                m = _decision_row(j + 1 - lag, n_fix, m_h)
                if m >= 0:
                    for c in range(2):
                        col = 2 * (n_y + lag - 1) + c
                        s = 0.0
                        v = x[j, col]
                        if ext and (v > edge or v < -edge):
                            for h in range(hn):
                                s += w1[h, col] * dlt[j, h]
                        else:
                            for h in range(hn):
                                s += w1[h, col] * hid[j, h]
                        grad[m, c] += s
        # the projected step
        moved = 0.0
        for m in range(m_h):
            for c in range(2):
                old = U[m, c]
                v = old - eta * grad[m, c]
                if v < u_lo[c]:
                    v = u_lo[c]
                elif v > u_hi[c]:
                    v = u_hi[c]
                U[m, c] = v
                moved = max(moved, abs(v - old))
        it += 1
        if moved < tol:
            stop = True
    return cost, it


@nb.njit(cache=True)
def _cost_only(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam,
               u_prev, x, hid, dlt, ypred):
    rollout(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred)
    cost = 0.0
    for j in range(ypred.shape[0]):
        for c in range(2):
            e = target[j, c] - ypred[j, c]
            cost += weight[j, c] * e * e
    return _add_move_cost(cost, U, u_prev, lam)


@nb.njit(cache=True)
def solve_gd_armijo(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam,
                    u_prev, u_lo, u_hi, n_iter, eta, tol, max_backtracks, sigma, grad, trial, x,
                    hid, dlt, gy, ypred):
    """Projected gradient descent (5)-(6) with a backtracking (Armijo) line search.

    Each iteration tries ``U - s dJ/dU`` projected onto the box, ``s = eta, eta/2, ...`` (at most
    ``max_backtracks`` halvings), and takes the first trial whose cost falls by at least
    ``sigma g'(U - trial)``; so the step suits the local curvature and the cost never rises
    (a fixed ``eta`` diverges where the curvature exceeds ``2 / eta``).  Stops when no trial is
    accepted, after ``n_iter`` iterations, or once no input moves more than ``tol``.  ``ypred``,
    ``x`` and ``hid`` end with the rollout of the returned ``U``.  Returns
    ``(cost, iterations)``.
    """
    m_h = U.shape[0]
    _clip(U, u_lo, u_hi)
    cost = cost_grad(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam,
                     u_prev, grad, x, hid, dlt, gy, ypred)
    it = 0
    accepted = True
    while it < n_iter:
        step = eta
        accepted = False
        moved = 0.0
        new = cost
        for _ in range(max_backtracks + 1):
            moved = 0.0
            dec = 0.0
            for m in range(m_h):
                for c in range(2):
                    v = U[m, c] - step * grad[m, c]
                    if v < u_lo[c]:
                        v = u_lo[c]
                    elif v > u_hi[c]:
                        v = u_hi[c]
                    trial[m, c] = v
                    moved = max(moved, abs(v - U[m, c]))
                    dec += grad[m, c] * (U[m, c] - v)
            new = _cost_only(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, trial, target,
                             weight, lam, u_prev, x, hid, dlt, ypred)
            if new <= cost - sigma * dec:
                accepted = True
                break
            step *= 0.5
        if not accepted:
            break
        for m in range(m_h):
            for c in range(2):
                U[m, c] = trial[m, c]
        it += 1
        if moved < tol or it == n_iter:
            cost = new
            break
        cost = cost_grad(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                         lam, u_prev, grad, x, hid, dlt, gy, ypred)
    if not accepted:
        cost = _cost_only(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                          lam, u_prev, x, hid, dlt, ypred)
    return cost, it


@nb.njit(cache=True)
def _cholesky_solve(a, b, out):
    """Solve ``a out = b`` for symmetric positive definite ``a`` (overwritten by its factor)."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if s <= 0.0:
            return False
        a[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / a[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= a[i, k] * out[k]
        out[i] = s / a[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= a[k, i] * out[k]
        out[i] = s / a[i, i]
    return True


@nb.njit(cache=True)
def _add_tracking_normal(target, weight, scale, ypred, sens, jtj, jtr):
    """Add ``scale`` times one trajectory's tracking rows to the normal equations: residuals
    ``sqrt(scale weight) (target - y)``, Jacobian ``-sqrt(scale weight) sens`` (upper triangle of
    ``jtj`` only)."""
    nc = jtr.shape[0]
    for j in range(ypred.shape[0]):
        for c in range(2):
            wjc = scale * weight[j, c]
            e = target[j, c] - ypred[j, c]
            for p in range(nc):
                sp = sens[j, c, p]
                jtr[p] -= wjc * sp * e
                for q in range(p, nc):
                    jtj[p, q] += wjc * sp * sens[j, c, q]


@nb.njit(cache=True)
def _late_cost(w1, b1, w2, b2, y_hist, u_hist_b, u_fix_b, n_fix_b, edge, U, target, weight,
               omega, x_b, hid_b, dlt_b, ypred_b):
    """``omega`` times the tracking part of cost (4) in the one-period-late scenario (0 without
    it)."""
    if omega <= 0.0:
        return 0.0
    return omega * _cost_only(w1, b1, w2, b2, y_hist, u_hist_b, u_fix_b, n_fix_b, edge, U,
                              target, weight, 0.0, U[0], x_b, hid_b, dlt_b, ypred_b)


@nb.njit(cache=True)
def solve_gn(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight, lam,
             u_prev, u_lo, u_hi, n_iter, mu0, tol, x, hid, dlt, ypred, sens, dx, a, jtj, jtj_d,
             jtr, step, trial):
    """Projected Levenberg-Marquardt on the sum of squares (4) at the design delay:
    :func:`solve_gn_two_delays` without the late scenario.  Returns ``(cost, iterations)``."""
    return solve_gn_two_delays(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target,
                               weight, lam, u_prev, u_lo, u_hi, n_iter, mu0, tol, x, hid, dlt,
                               ypred, sens, dx, a, jtj, jtj_d, jtr, step, trial, u_hist, u_fix,
                               n_fix, 0.0, x, hid, dlt, ypred, sens)


@nb.njit(cache=True)
def solve_gn_two_delays(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                        lam, u_prev, u_lo, u_hi, n_iter, mu0, tol, x, hid, dlt, ypred, sens, dx,
                        a, jtj, jtj_d, jtr, step, trial, u_hist_b, u_fix_b, n_fix_b, omega,
                        x_b, hid_b, dlt_b, ypred_b, sens_b):
    """Projected Levenberg-Marquardt on the sum of squares (4), at the design delay and, with
    weight ``omega``, one period later.

    Residuals ``sqrt(weight) (target - y)`` and ``sqrt(lam) dU``; the step solves
    ``(J'J + mu I) d = -J'r``, is clipped to the box and accepted when the cost falls (``mu``
    shrinks), else ``mu`` grows tenfold.  The plan starts projected onto the box, so no
    infeasible plan is kept.  Returns ``(cost, iterations)``.

    With ``omega > 0`` the cost also has ``omega`` times the tracking rows of the *late*
    scenario: the same network and measured outputs, the inputs one period later
    (``u_hist_b`` = ``u(k-2), ..., u(k-1-n_u)``, ``u_fix_b`` = ``u(k-1)`` then ``u_fix``,
    ``n_fix_b = n_fix + 1``), tracking the same target; ``x_b ... sens_b`` are its buffers
    (shapes as ``x ... sens``).
    ``ypred`` and ``x`` hold the nominal scenario's rollout on return.

    :func:`solve_gn_true_force` without the true-force terms (its buffers are never touched
    then, so the nominal ones stand in for them).
    """
    return solve_gn_true_force(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target,
                               weight, lam, u_prev, u_lo, u_hi, n_iter, mu0, tol, x, hid, dlt,
                               ypred, sens, dx, a, jtj, jtj_d, jtr, step, trial, u_hist_b,
                               u_fix_b, n_fix_b, omega, x_b, hid_b, dlt_b, ypred_b, sens_b,
                               0.0, 0.0, 0.0, 0.0, u_lo, u_lo, ypred, ypred, ypred, jtr)


@nb.njit(cache=True)
def true_force(ypred, y0, a_f, force):
    """The force behind a first-order sensor filter, from its readings: ``force[j]`` (H, 2) is
    the force over period ``k + j``, ``(y(k+1+j) - a_f y(k+j)) / (1 - a_f)``, with
    ``ypred[j] = y(k+1+j)`` and ``y0 = y(k)`` (the measurement, row 0); ``a_f`` in [0, 1) is
    ``exp(-T / tau)`` of the filter.  Exact for a piecewise-constant force; affine, so it holds
    in the scaled output space as in N."""
    inv = 1.0 / (1.0 - a_f)
    for j in range(ypred.shape[0]):
        for c in range(2):
            prev = y0[c] if j == 0 else ypred[j - 1, c]
            force[j, c] = (ypred[j, c] - a_f * prev) * inv


@nb.njit(cache=True)
def overshoot_directions(target, y0, share, band_s, floor_s, os_sign, os_eps):
    """The overshoot bound's direction and allowance per row and end, frozen for a solve:
    ``os_sign[j, c]`` is the sign of ``target[j, c] - y0[c]`` where its size exceeds
    ``band_s[c]`` (else 0: no bound), ``os_eps[j, c] = max(share |target - y0|, floor_s[c])``
    the overshoot allowed beyond the target (scaled units)."""
    for j in range(target.shape[0]):
        for c in range(2):
            d = target[j, c] - y0[c]
            size = abs(d)
            if size > band_s[c]:
                os_sign[j, c] = 1.0 if d > 0.0 else -1.0
                os_eps[j, c] = max(share * size, floor_s[c])
            else:
                os_sign[j, c] = 0.0
                os_eps[j, c] = 0.0


@nb.njit(cache=True)
def true_force_cost(target, weight, ypred, y0, a_f, w_f, rho, os_sign, os_eps, force):
    """The true-force terms of the cost: ``sum w_f weight (target - f)^2`` plus
    ``rho sum max(0, s (f - target) - eps)^2`` over the rows with a direction ``s``
    (:func:`overshoot_directions`); ``force`` (H, 2) receives ``f`` (:func:`true_force`)."""
    true_force(ypred, y0, a_f, force)
    cost = 0.0
    for j in range(ypred.shape[0]):
        for c in range(2):
            e = target[j, c] - force[j, c]
            cost += w_f * weight[j, c] * e * e
            s = os_sign[j, c]
            if s != 0.0:
                v = s * (force[j, c] - target[j, c]) - os_eps[j, c]
                if v > 0.0:
                    cost += rho * v * v
    return cost


@nb.njit(cache=True)
def _add_true_force_normal(target, weight, a_f, w_f, rho, os_sign, os_eps, force, sens, dforce,
                           jtj, jtr):
    """Add the true-force rows to the normal equations (upper triangle of ``jtj``): tracking
    residuals ``sqrt(w_f weight) (target - f)`` and overshoot residuals
    ``sqrt(rho) max(0, s (f - target) - eps)``, with the Jacobian rows of ``f``,
    ``(sens[j] - a_f sens[j-1]) / (1 - a_f)`` (``sens[0] / (1 - a_f)`` at row 0: ``y(k)`` is
    measured); ``force`` holds ``f`` of the current plan."""
    nc = jtr.shape[0]
    inv = 1.0 / (1.0 - a_f)
    for j in range(force.shape[0]):
        for c in range(2):
            for p in range(nc):
                prev = 0.0 if j == 0 else sens[j - 1, c, p]
                dforce[p] = (sens[j, c, p] - a_f * prev) * inv
            wjc = w_f * weight[j, c]
            e = target[j, c] - force[j, c]
            if wjc > 0.0:
                for p in range(nc):
                    sp = dforce[p]
                    jtr[p] -= wjc * sp * e
                    for q in range(p, nc):
                        jtj[p, q] += wjc * sp * dforce[q]
            s = os_sign[j, c]
            if s != 0.0 and rho > 0.0:
                v = s * (force[j, c] - target[j, c]) - os_eps[j, c]
                if v > 0.0:
                    for p in range(nc):
                        sp = dforce[p]
                        jtr[p] += rho * s * v * sp
                        for q in range(p, nc):
                            jtj[p, q] += rho * sp * dforce[q]


@nb.njit(cache=True)
def solve_gn_true_force(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                        lam, u_prev, u_lo, u_hi, n_iter, mu0, tol, x, hid, dlt, ypred, sens, dx,
                        a, jtj, jtj_d, jtr, step, trial, u_hist_b, u_fix_b, n_fix_b, omega,
                        x_b, hid_b, dlt_b, ypred_b, sens_b, a_f, w_f, rho, share, band_s,
                        floor_s, force, os_sign, os_eps, dforce):
    """:func:`solve_gn_two_delays` with the true contact force behind the sensor in the cost.

    The force over period ``k + j`` is predicted from the nominal rollout and the sensor's
    first-order filter (:func:`true_force`, ``a_f = exp(-T / tau)``); the cost gains
    ``w_f`` times its tracking rows and, with ``rho``, a soft bound on its overshoot beyond the
    target in the step's direction (:func:`overshoot_directions` with ``share``, ``band_s``,
    ``floor_s`` (2,), frozen from ``target`` and the measured ``y_hist[0]`` at the start;
    :func:`true_force_cost`).  The late scenario keeps its measured-force rows only.  With
    ``w_f = rho = 0`` this is :func:`solve_gn_two_delays` operation for operation, and the
    buffers ``force``, ``os_sign``, ``os_eps`` (H, 2) and ``dforce`` (2M,) are not touched.
    Returns ``(cost, iterations)``.
    """
    tf = w_f > 0.0 or rho > 0.0
    y0 = y_hist[0]
    if tf:
        overshoot_directions(target, y0, share, band_s, floor_s, os_sign, os_eps)
    m_h = U.shape[0]
    nc = 2 * m_h
    mu = mu0
    _clip(U, u_lo, u_hi)
    cost = _cost_only(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                      lam, u_prev, x, hid, dlt, ypred)
    if tf:
        cost += true_force_cost(target, weight, ypred, y0, a_f, w_f, rho, os_sign, os_eps,
                                force)
    cost += _late_cost(w1, b1, w2, b2, y_hist, u_hist_b, u_fix_b, n_fix_b, edge, U, target,
                       weight, omega, x_b, hid_b, dlt_b, ypred_b)
    it = 0
    while it < n_iter:
        it += 1
        jacobian(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred, sens,
                 dx, a)
        for p in range(nc):
            jtr[p] = 0.0
            for q in range(nc):
                jtj[p, q] = 0.0
        # output residuals: r = sqrt(w)(t - y), J = -sqrt(w) S
        _add_tracking_normal(target, weight, 1.0, ypred, sens, jtj, jtr)
        if tf:
            true_force(ypred, y0, a_f, force)
            _add_true_force_normal(target, weight, a_f, w_f, rho, os_sign, os_eps, force, sens,
                                   dforce, jtj, jtr)
        if omega > 0.0:
            jacobian(w1, b1, w2, b2, y_hist, u_hist_b, u_fix_b, n_fix_b, edge, U, x_b, hid_b,
                     dlt_b, ypred_b, sens_b, dx, a)
            _add_tracking_normal(target, weight, omega, ypred_b, sens_b, jtj, jtr)
        # input-move residuals: r_m = sqrt(lam)(U[m] - U[m-1])
        for m in range(m_h):
            for c in range(2):
                prev = u_prev[c] if m == 0 else U[m - 1, c]
                d = U[m, c] - prev
                p = 2 * m + c
                jtr[p] += lam * d
                jtj[p, p] += lam
                if m > 0:
                    jtr[p - 2] -= lam * d
                    jtj[p - 2, p - 2] += lam
                    jtj[p - 2, p] -= lam
        for p in range(nc):
            for q in range(p):
                jtj[p, q] = jtj[q, p]
        accepted = False
        moved = 0.0
        # The damping schedule below stands again in solve_gn_ref (kernels_ref.py) on purpose:
        # the compiled kernel and its numpy reference are two implementations, held equal by
        # tests/control/test_kernels.py::test_solvers_equal_reference.
        for _ in range(8):
            # the factorisation overwrites its matrix: damp a copy
            for p in range(nc):
                for q in range(nc):
                    jtj_d[p, q] = jtj[p, q]
                jtj_d[p, p] += mu * (1.0 + jtj[p, p])
            ok = _cholesky_solve(jtj_d, jtr, step)
            if not ok:
                mu *= 10.0
                continue
            moved = 0.0
            for m in range(m_h):
                for c in range(2):
                    v = U[m, c] - step[2 * m + c]
                    if v < u_lo[c]:
                        v = u_lo[c]
                    elif v > u_hi[c]:
                        v = u_hi[c]
                    trial[m, c] = v
                    moved = max(moved, abs(v - U[m, c]))
            new = _cost_only(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, trial, target,
                             weight, lam, u_prev, x, hid, dlt, ypred)
            if tf:
                new += true_force_cost(target, weight, ypred, y0, a_f, w_f, rho, os_sign,
                                       os_eps, force)
            new += _late_cost(w1, b1, w2, b2, y_hist, u_hist_b, u_fix_b, n_fix_b, edge, trial,
                              target, weight, omega, x_b, hid_b, dlt_b, ypred_b)
            if new <= cost:
                for m in range(m_h):
                    for c in range(2):
                        U[m, c] = trial[m, c]
                cost = new
                mu = max(mu * 0.3, 1e-9)
                accepted = True
                break
            mu *= 10.0
        if not accepted or moved < tol:
            break
    cost = _late_cost(w1, b1, w2, b2, y_hist, u_hist_b, u_fix_b, n_fix_b, edge, U, target,
                      weight, omega, x_b, hid_b, dlt_b, ypred_b)
    cost += _cost_only(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                       lam, u_prev, x, hid, dlt, ypred)
    if tf:
        cost += true_force_cost(target, weight, ypred, y0, a_f, w_f, rho, os_sign, os_eps,
                                force)
    return cost, it


@nb.njit(cache=True)
def solve_gd_al(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target, n_main, lam,
                u_prev, u_lo, u_hi, n_outer, n_inner, eta, rho, max_backtracks, sigma, lagr,
                target_al, weight_al, grad, trial, x, hid, dlt, gy, ypred):
    """Terminal-constrained NN-MPC by an augmented Lagrangian around :func:`solve_gd` (or, with
    ``max_backtracks > 0``, :func:`solve_gd_armijo` with that many halvings and Armijo factor
    ``sigma``).

    Rows ``0..n_main-1`` of ``target`` are the tracked horizon (weight 1), the rest the equality
    constraints ``target - y = 0`` (14).  ``lagr`` (H, 2) holds the multipliers (warm-started by
    the caller, updated here by ``mu <- mu + rho h``).  The inner problem uses ``eta`` scaled by
    ``1 / (1 + rho)`` for stability.  Returns ``(cost of (4) on the main rows, max |h|,
    iterations)``.
    """
    horizon = target.shape[0]
    total = 0
    eta_in = eta / (1.0 + rho)
    for _ in range(n_outer):
        for j in range(horizon):
            for c in range(2):
                if j < n_main:
                    target_al[j, c] = target[j, c]
                    weight_al[j, c] = 1.0
                else:
                    target_al[j, c] = target[j, c] + lagr[j, c] / rho
                    weight_al[j, c] = 0.5 * rho
        if max_backtracks > 0:
            _, it = solve_gd_armijo(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U,
                                    target_al, weight_al, lam, u_prev, u_lo, u_hi, n_inner,
                                    eta_in, 0.0, max_backtracks, sigma, grad, trial, x, hid,
                                    dlt, gy, ypred)
        else:
            _, it = solve_gd(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, target_al,
                             weight_al, lam, u_prev, u_lo, u_hi, n_inner, eta_in, 0.0, grad, x,
                             hid, dlt, gy, ypred)
        total += it
        # h = r - y at the constrained rows; mu <- mu + rho h
        for j in range(n_main, horizon):
            for c in range(2):
                lagr[j, c] += rho * (target[j, c] - ypred[j, c])
    cost = 0.0
    resid = 0.0
    for j in range(horizon):
        for c in range(2):
            e = target[j, c] - ypred[j, c]
            if j < n_main:
                cost += e * e
            else:
                resid = max(resid, abs(e))
    return _add_move_cost(cost, U, u_prev, lam), resid, total


@nb.njit(cache=True)
def solve_minmax_gd(w1, b1, w2, b2_set, y_hist, u_hist, u_fix, n_fix, edge, U, target, weight,
                    lam, u_prev, u_lo, u_hi, n_iter, eta, grad, grad_best, trial, x, hid, dlt,
                    gy, ypred):
    """Min-max NN-MPC: minimise ``max_s J(U; b2_set[s])`` by projected subgradient descent.

    ``b2_set`` (S, 2) lists the output biases of the uncertainty set's vertices.  Each iteration
    steps along the gradient of the worst scenario with step ``eta / sqrt(1 + n / 10)``; the best
    iterate is kept in ``U``.  ``ypred`` ends with the nominal (first scenario) prediction.
    Returns ``(worst-case cost, iterations)``.
    """
    n_s = b2_set.shape[0]
    best = np.inf
    _clip(U, u_lo, u_hi)
    for m in range(U.shape[0]):
        for c in range(2):
            trial[m, c] = U[m, c]
    for it in range(n_iter + 1):
        worst = -np.inf
        for s in range(n_s):
            cs = cost_grad(w1, b1, w2, b2_set[s], y_hist, u_hist, u_fix, n_fix, edge, trial,
                           target, weight, lam, u_prev, grad, x, hid, dlt, gy, ypred)
            if cs > worst:
                worst = cs
                for m in range(U.shape[0]):
                    for c in range(2):
                        grad_best[m, c] = grad[m, c]
        if worst < best:
            best = worst
            for m in range(U.shape[0]):
                for c in range(2):
                    U[m, c] = trial[m, c]
        if it == n_iter:
            break
        step = eta / math.sqrt(1.0 + it / 10.0)
        for m in range(U.shape[0]):
            for c in range(2):
                trial[m, c] -= step * grad_best[m, c]
        _clip(trial, u_lo, u_hi)
    rollout(w1, b1, w2, b2_set[0], y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred)
    return best, n_iter


@nb.njit(cache=True)
def online_weight_step(w1, b1, w2, b2, x_s, y_s, rate, hid):
    """One stochastic-gradient step of every weight on one sample (full online update, [18]).

    Minimises ``||y_s - net(x_s)||^2`` along its gradient with step ``rate``; updates ``w1``,
    ``b1``, ``w2``, ``b2`` in place.  ``hid`` (hidden,) is workspace.  Returns the squared
    error before the step.
    """
    hn = w1.shape[0]
    n_in = w1.shape[1]
    for h in range(hn):
        s = b1[h]
        for i in range(n_in):
            s += w1[h, i] * x_s[i]
        hid[h] = _tanh(s)
    e0 = 0.0
    e1 = 0.0
    for c in range(2):
        s = b2[c]
        for h in range(hn):
            s += w2[c, h] * hid[h]
        if c == 0:
            e0 = y_s[0] - s
        else:
            e1 = y_s[1] - s
    # dL/dyhat = -2 e
    for h in range(hn):
        g = -2.0 * (w2[0, h] * e0 + w2[1, h] * e1) * (1.0 - hid[h] * hid[h])
        for i in range(n_in):
            w1[h, i] -= rate * g * x_s[i]
        b1[h] -= rate * g
    for h in range(hn):
        w2[0, h] += rate * 2.0 * e0 * hid[h]
        w2[1, h] += rate * 2.0 * e1 * hid[h]
    b2[0] += rate * 2.0 * e0
    b2[1] += rate * 2.0 * e1
    return e0 * e0 + e1 * e1


@nb.njit(cache=True)
def disturbance_update(b2, d_u, gain_inv, offset_to_bias, y_s, pred_s, gain, input_model,
                       at_limit, b2_ref, d_bound, u_last_s):
    """Algorithm 1 lines 10-12 with gain ``gain``, anti-windup, and the model's box.

    The one-step error ``e = y_s - pred_s`` goes into the output bias (``b2 += gain e``) or,
    with ``input_model``, into the input-offset estimate (``d_u += gain gain_inv e``).  While
    the command of channel ``c`` sits at a limit (``at_limit[c]`` nonzero) that channel's
    estimate never grows in magnitude (``|d_u[c]|``, or ``|b2[c] - b2_ref[c]|``); ``|d_u[c]|``
    never exceeds ``d_bound[c]`` (the span of the command box: no larger offset can be
    compensated).  With ``input_model`` the offset also never takes the network's input
    ``u_last_s[c] + d_u[c]`` (the last command, scaled) further beyond the model's box
    ``[-1, 1]`` than it already is: there the network is only extrapolated, and an offset that
    keeps growing where the extrapolated network is flat never removes the error.  The part
    ``delta`` of the correction the offset cannot take goes into the output bias as
    ``offset_to_bias @ delta`` (``offset_to_bias`` the static gain ``G``: so ``b2`` takes
    ``gain`` times that part of the error, Algorithm 1's own output-bias update), which acts on
    the prediction everywhere.
    Updates in place.
    """
    e0 = y_s[0] - pred_s[0]
    e1 = y_s[1] - pred_s[1]
    if input_model:
        n0 = d_u[0] + gain * (gain_inv[0, 0] * e0 + gain_inv[0, 1] * e1)
        n1 = d_u[1] + gain * (gain_inv[1, 0] * e0 + gain_inv[1, 1] * e1)
        left0 = 0.0
        left1 = 0.0
        for c in range(2):
            n = n0 if c == 0 else n1
            v = n
            if at_limit[c] != 0.0 and abs(v) > abs(d_u[c]):
                v = d_u[c]
            if v > d_bound[c]:
                v = d_bound[c]
            elif v < -d_bound[c]:
                v = -d_bound[c]
            hi = max(1.0 - u_last_s[c], d_u[c])
            lo = min(-1.0 - u_last_s[c], d_u[c])
            if v > hi:
                v = hi
            elif v < lo:
                v = lo
            if c == 0:
                left0 = n - v
            else:
                left1 = n - v
            d_u[c] = v
        o0 = offset_to_bias[0, 0] * left0 + offset_to_bias[0, 1] * left1
        o1 = offset_to_bias[1, 0] * left0 + offset_to_bias[1, 1] * left1
        for c in range(2):
            v = b2[c] + (o0 if c == 0 else o1)
            if at_limit[c] != 0.0 and abs(v - b2_ref[c]) > abs(b2[c] - b2_ref[c]):
                continue
            b2[c] = v
    else:
        for c in range(2):
            v = b2[c] + gain * (e0 if c == 0 else e1)
            if at_limit[c] != 0.0 and abs(v - b2_ref[c]) > abs(b2[c] - b2_ref[c]):
                continue
            b2[c] = v


@nb.njit(cache=True)
def step_flags(u_apply, u_lo, u_hi, x0, tol, at_limit):
    """Status of a step: ``at_limit[c] = 1`` where the command ``u_apply[c]`` is within ``tol`` of
    its limit (else 0); returns whether a feature of ``x0`` lies beyond the identification box
    ``[-1 - tol, 1 + tol]`` (the model extrapolated)."""
    for c in range(2):
        at_limit[c] = 1.0 if (u_apply[c] <= u_lo[c] + tol or u_apply[c] >= u_hi[c] - tol) else 0.0
    for i in range(x0.shape[0]):
        if abs(x0[i]) > 1.0 + tol:
            return True
    return False
