"""One whole period of the Gauss-Newton NN-MPC in one compiled call.

:func:`gn_period` is :meth:`flexmpc.control.nnmpc.NNMPC.step`'s body for the Gauss-Newton
solver (``adaptive``, ``nnmpc-gn`` and their variants): the estimator's update from the last
one-step error, the shift of the histories, the scaled reference, the disturbance estimate on
every command row, the warm start, :func:`~flexmpc.control.kernels.solve_gn_true_force`, the
step's status flags and the unscaled command and prediction. The controller's Python body
(``NNMPC._step_python``) stays its plain twin: the two are held equal, bit for bit, by
``tests/control/test_kernel_period.py``. Written once in numpy arrays and numba, so the loop
costs what its kernel costs: every small array operation of the Python body is a call of about
a microsecond, and there are some fifty of them.

Status codes (the ``status`` returned): :data:`CODE_OK`, :data:`CODE_SATURATED`,
:data:`CODE_EXTRAPOLATING`, :data:`CODE_NONFINITE`; a negative code (:data:`CODE_BAD_MEASUREMENT`,
:data:`CODE_BAD_REFERENCE`) refuses the input before any state changes.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from flexmpc.control.kernels import (
    disturbance_update,
    online_weight_step,
    solve_gn_true_force,
    step_flags,
)

__all__ = ["gn_period", "CODE_OK", "CODE_SATURATED", "CODE_EXTRAPOLATING", "CODE_NONFINITE",
           "CODE_BAD_MEASUREMENT", "CODE_BAD_REFERENCE"]

CODE_OK = 0
CODE_SATURATED = 1
CODE_EXTRAPOLATING = 2
CODE_NONFINITE = 3
#: The measurement was not finite: nothing was changed.
CODE_BAD_MEASUREMENT = -1
#: A tracked reference row was not finite: nothing was changed.
CODE_BAD_REFERENCE = -2


@nb.njit(cache=True)
def gn_period(y_N, r_N, have_pred, y_min, y_gain, w1, b1, w2, b2, b2_identified, offset_s,
              gain_inv, offset_to_bias, bias_to_offset, offset_bound_s, bias_gain, input_model,
              online_rate, x_last, hid_est, pred_s, at_limit, d_last, y_hist, target, weight,
              u_all,
              eff_all, u_fix_late, late_weight, lam, edge, n_fix, warm_start, U, n_iter, mu0,
              tol, x, hid, dlt, ypred, sens, dx, a, jtj, jtj_d, jtr, step, trial, x_late,
              hid_late, dlt_late, ypred_late, sens_late, lo_s, hi_s, limit_tol, out_gain,
              out_min, out, tf_a, tf_weight, os_weight, os_share, os_band_s, os_floor_s, force,
              os_sign, os_eps, dforce):
    """One period ``y(k), r(k+1..k+P) -> u(k)`` of the Gauss-Newton NN-MPC, in place.

    Parameters
    ----------
    y_N : ndarray, shape (2,)
        The measurement ``y(k)``, N.
    r_N : ndarray, shape (>= H, 2)
        The reference preview ``r(k+1), ...``, N; its first ``H = target.shape[0]`` rows are
        tracked.
    have_pred : bool
        Whether ``pred_s`` holds the last period's one-step prediction of ``y(k)``.
    y_min, y_gain : ndarray, shape (2,)
        The model's output scaling: ``y_s = (y - y_min) y_gain - 1``.
    w1, b1, w2, b2 : ndarray
        The network in use (``b2`` and, with ``online_rate``, all four updated in place).
    b2_identified : ndarray, shape (2,)
        The identified output bias (the anti-windup's reference).
    offset_s, gain_inv, offset_to_bias, offset_bound_s, bias_gain, input_model
        The disturbance estimate and its law (:func:`~flexmpc.control.kernels.disturbance_update`).
    bias_to_offset : ndarray, shape (2, 2)
        ``G^-1``: the output bias beyond the identified one as an equivalent input offset.
    online_rate : float
        The online weight update's step (0: none); ``x_last``, ``hid_est`` its buffers.
    pred_s, at_limit, d_last : ndarray, shape (2,)
        The last prediction (scaled), the channels whose command sat at a limit, and the
        disturbance estimate the last plan was made with; updated for the next period.
    y_hist : ndarray, shape (n_y, 2)
        ``y(k-1), ...`` on entry, ``y(k), ...`` on return, scaled.
    target, weight : ndarray, shape (H, 2)
        The tracked reference (filled, scaled) and the rows' weights.
    u_all, eff_all : ndarray, shape (n_u + 5, 2)
        The command-side rows (:meth:`~flexmpc.control.problem.PeriodData.u_rows_shape`) as
        commanded and as the network sees them (``u_all + offset_s``, filled here).
    u_fix_late : ndarray, shape (2, 2)
        The late scenario's fixed inputs (filled where ``late_weight > 0``).
    late_weight, lam, edge, n_fix
        The problem (:class:`~flexmpc.control.problem.PeriodData`).
    warm_start : bool
        Start from the last plan shifted (else from the last command).
    U : ndarray, shape (M, 2)
        The plan, scaled as the network sees it; the solution on return.
    n_iter, mu0, tol
        The Gauss-Newton settings; ``x`` ... ``sens_late`` its workspace
        (:class:`~flexmpc.control.kernels.Workspace`).
    lo_s, hi_s : ndarray, shape (2,)
        The command box, scaled; ``limit_tol`` the tolerance of "at a limit" and of the model's
        box.
    out_gain, out_min : ndarray, shape (2, 2)
        Rows (command, output): the unscaling ``v = (v_s + 1) / gain + min``.
    out : ndarray, shape (3, 2)
        Filled: row 0 the command ``u(k)``, V; row 1 the prediction of ``y(k+1)``, N; row 2
        (with ``input_model``) the whole disturbance estimate as an input offset, V: the
        offset, and what the output bias carries beyond the identified one back through the
        static gain.
    tf_a, tf_weight, os_weight, os_share, os_band_s, os_floor_s
        The true-force terms (:meth:`~flexmpc.control.problem.PeriodData.true_force_args`);
        ``force`` ... ``dforce`` their buffers.

    Returns
    -------
    cost : float
    iterations : int
    status : int
        One of the ``CODE_*`` constants.
    extrapolating : bool
        A feature of the prediction lay beyond the identification box.
    """
    if not (math.isfinite(y_N[0]) and math.isfinite(y_N[1])):
        return math.nan, 0, CODE_BAD_MEASUREMENT, False
    for i in range(target.shape[0]):
        if not (math.isfinite(r_N[i, 0]) and math.isfinite(r_N[i, 1])):
            return math.nan, 0, CODE_BAD_REFERENCE, False
    n_u = u_all.shape[0] - 5
    ys0 = (y_N[0] - y_min[0]) * y_gain[0] - 1.0
    ys1 = (y_N[1] - y_min[1]) * y_gain[1] - 1.0
    if have_pred:
        ys = np.empty(2)
        ys[0], ys[1] = ys0, ys1
        if online_rate > 0.0:
            online_weight_step(w1, b1, w2, b2, x_last, ys, online_rate, hid_est)
        if bias_gain > 0.0:
            disturbance_update(b2, offset_s, gain_inv, offset_to_bias, ys, pred_s, bias_gain,
                               input_model, at_limit, b2_identified, offset_bound_s, u_all[0])
    for i in range(y_hist.shape[0] - 1, 0, -1):
        y_hist[i, 0] = y_hist[i - 1, 0]
        y_hist[i, 1] = y_hist[i - 1, 1]
    y_hist[0, 0], y_hist[0, 1] = ys0, ys1
    for i in range(target.shape[0]):
        for c in range(2):
            target[i, c] = (r_N[i, c] - y_min[c]) * y_gain[c] - 1.0
    d0, d1 = offset_s[0], offset_s[1]
    for i in range(u_all.shape[0]):
        eff_all[i, 0] = u_all[i, 0] + d0
        eff_all[i, 1] = u_all[i, 1] + d1
    if late_weight > 0.0:
        u_fix_late[0] = eff_all[0]
        u_fix_late[1] = eff_all[n_u + 1]
    up_eff = eff_all[n_u + 2]
    if warm_start and have_pred:
        m = U.shape[0]
        for i in range(m - 1):
            U[i, 0], U[i, 1] = U[i + 1, 0], U[i + 1, 1]
        s0, s1 = d0 - d_last[0], d1 - d_last[1]
        for i in range(m):
            U[i, 0] += s0
            U[i, 1] += s1
    else:
        for i in range(U.shape[0]):
            U[i, 0], U[i, 1] = up_eff[0], up_eff[1]
    d_last[0], d_last[1] = d0, d1
    cost, iters = solve_gn_true_force(
        w1, b1, w2, b2, y_hist, eff_all[:n_u], eff_all[n_u + 1:n_u + 2], n_fix, edge, U, target,
        weight, lam, up_eff, eff_all[n_u + 3], eff_all[n_u + 4], n_iter, mu0, tol, x, hid, dlt,
        ypred, sens, dx, a, jtj, jtj_d, jtr, step, trial, eff_all[1:n_u + 1], u_fix_late,
        n_fix + 1, late_weight, x_late, hid_late, dlt_late, ypred_late, sens_late, tf_a,
        tf_weight, os_weight, os_share, os_band_s, os_floor_s, force, os_sign, os_eps, dforce)
    status = CODE_OK
    if not (math.isfinite(cost) and math.isfinite(U.sum())):
        status = CODE_NONFINITE
        for i in range(U.shape[0]):
            U[i, 0], U[i, 1] = up_eff[0], up_eff[1]
        ypred[0, 0], ypred[0, 1] = y_hist[0, 0], y_hist[0, 1]
    u_apply = u_all[n_u + 1].copy()
    if n_fix != 1:
        u_apply[0], u_apply[1] = U[0, 0] - d0, U[0, 1] - d1
    extrapolating = step_flags(u_apply, lo_s, hi_s, x[0], limit_tol, at_limit)
    if status == CODE_OK:
        if at_limit[0] != 0.0 or at_limit[1] != 0.0:
            status = CODE_SATURATED
        elif extrapolating:
            status = CODE_EXTRAPOLATING
    pred_s[0], pred_s[1] = ypred[0, 0], ypred[0, 1]
    if online_rate > 0.0:
        x_last[:] = x[0]
    for i in range(n_u, 0, -1):
        u_all[i, 0], u_all[i, 1] = u_all[i - 1, 0], u_all[i - 1, 1]
    u_all[0, 0], u_all[0, 1] = u_apply[0], u_apply[1]
    if n_fix == 1:
        for c in range(2):
            u_all[n_u + 1, c] = U[0, c] - offset_s[c]
            u_all[n_u + 2, c] = U[0, c] - offset_s[c]
    else:
        u_all[n_u + 2, 0], u_all[n_u + 2, 1] = u_apply[0], u_apply[1]
    for c in range(2):
        out[0, c] = (u_apply[c] + 1.0) / out_gain[0, c] + out_min[0, c]
        out[1, c] = (pred_s[c] + 1.0) / out_gain[1, c] + out_min[1, c]
    if input_model:
        e0, e1 = b2[0] - b2_identified[0], b2[1] - b2_identified[1]
        for c in range(2):
            d_total = offset_s[c] + (bias_to_offset[c, 0] * e0 + bias_to_offset[c, 1] * e1)
            out[2, c] = d_total / out_gain[0, c]
    return cost, iters, status, extrapolating
