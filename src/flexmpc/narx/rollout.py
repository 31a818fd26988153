"""The NARX map's multistep rollout: one compiled kernel (numba) and one numpy reference.

Both :mod:`flexmpc.control` (the MPC's prediction (7)) and :mod:`flexmpc.ident`
(:meth:`~flexmpc.ident.NarxNet.simulate`) use these.  Conventions (C-contiguous float64, scaled
units):

* ``y_hist`` (n_y, 2): past outputs, most recent first: ``y(k), y(k-1), ...``.
* ``u_hist`` (n_u, 2): past inputs, most recent first: ``u(k-1), u(k-2), ...``.
* ``u_fix`` (max(n_fix, 1), 2): inputs ``u(k), ..., u(k+n_fix-1)`` already decided.
* ``U`` (M, 2): inputs ``u(k+n_fix), ..., u(k+n_fix+M-1)``; later inputs hold ``U[M-1]``.
* Feature of step ``j`` (predicting ``y(k+1+j)``): ``[y lags 1..n_y, u lags 1..n_u]``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["tanh", "hidden_unit", "outside", "rollout", "rollout_steps", "input_sequence",
           "network_ref", "rollout_ref", "free_run"]


@nb.njit(cache=True, inline="always")
def tanh(x):
    """``tanh(x)`` within 2 ulp, inlined: a rational function (Cephes) below 0.625, else
    ``1 - 2 / (exp(2|x|) + 1)``.  About twice as fast as the C library's ``tanh``; the exported
    C step (:mod:`flexmpc.codegen`) uses the same arithmetic."""
    a = abs(x)
    if a < 0.625:
        z = x * x
        p = (-9.64399179425052238628e-1 * z - 9.92877231001918586564e1) * z \
            - 1.61468768441708447952e3
        q = ((z + 1.12811678491632931402e2) * z + 2.23548839060100448583e3) * z \
            + 4.84406305325125486048e3
        return x + x * z * p / q
    if a > 22.0:
        r = 1.0
    else:
        r = 1.0 - 2.0 / (math.exp(2.0 * a) + 1.0)
    return r if x > 0 else -r


@nb.njit(cache=True, inline="always")
def hidden_unit(w1, b1, x, j, h, edge):
    """Hidden unit ``h`` at step ``j`` with the first-order extension beyond ``[-edge, edge]``:
    returns ``(t, delta)``, ``t = tanh(w1 clip(x) + b1)`` and ``delta = w1 (x - clip(x))``; the
    unit's value is ``t + (1 - t^2) delta``."""
    s = b1[h]
    dl = 0.0
    for i in range(w1.shape[1]):
        v = x[j, i]
        if v > edge:
            s += w1[h, i] * edge
            dl += w1[h, i] * (v - edge)
        elif v < -edge:
            s += w1[h, i] * (-edge)
            dl += w1[h, i] * (v + edge)
        else:
            s += w1[h, i] * v
    return tanh(s), dl


@nb.njit(cache=True, inline="always")
def outside(x, j, edge):
    """Whether a feature of step ``j`` lies beyond ``[-edge, edge]`` (never for ``inf``: one
    comparison, so the network without extension pays nothing in the hot loops)."""
    if edge == math.inf:
        return False
    for i in range(x.shape[1]):
        if x[j, i] > edge or x[j, i] < -edge:
            return True
    return False


@nb.njit(cache=True, inline="always")
def rollout_steps(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred):
    """The body of :func:`rollout`, inlined into its compiled callers.

    A compiled caller that runs the rollout on every iteration (``solve_gd`` of
    :mod:`flexmpc.control.kernels`) calls this instead of :func:`rollout`: the inlining spares
    the call's reference count per array argument, which doubled the time of that step.
    """
    n_y = y_hist.shape[0]
    n_u = u_hist.shape[0]
    hn = w1.shape[0]
    n_in = w1.shape[1]
    horizon = ypred.shape[0]
    m_last = U.shape[0] - 1  # inputs beyond the control horizon hold U[M-1]
    for j in range(horizon):
        # y lags: y(k+1+j-l), l = 1..n_y; index into ypred is j-l, into y_hist l-j-1
        for lag in range(1, n_y + 1):
            idx = j - lag
            for c in range(2):
                x[j, 2 * (lag - 1) + c] = ypred[idx, c] if idx >= 0 else y_hist[-idx - 1, c]
        # u lags: u(k+i), i = j+1-l; from u_hist (i < 0), u_fix (i < n_fix), else U (held)
        for lag in range(1, n_u + 1):
            i = j + 1 - lag
            for c in range(2):
                if i < 0:
                    v = u_hist[-i - 1, c]
                elif i < n_fix:
                    v = u_fix[i, c]
                else:
                    m = i - n_fix
                    if m > m_last:
                        m = m_last
                    v = U[m, c]
                x[j, 2 * (n_y + lag - 1) + c] = v
        if outside(x, j, edge):
            for h in range(hn):
                t, dl = hidden_unit(w1, b1, x, j, h, edge)
                hid[j, h] = t
                dlt[j, h] = dl
            for c in range(2):
                s = b2[c]
                for h in range(hn):
                    t = hid[j, h]
                    s += w2[c, h] * (t + (1.0 - t * t) * dlt[j, h])
                ypred[j, c] = s
            continue
        for h in range(hn):
            s = b1[h]
            for i in range(n_in):
                s += w1[h, i] * x[j, i]
            hid[j, h] = tanh(s)
        for c in range(2):
            s = b2[c]
            for h in range(hn):
                s += w2[c, h] * hid[j, h]
            ypred[j, c] = s


@nb.njit(cache=True)
def rollout(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred):
    """Multistep prediction (7): fills ``ypred`` (H, 2), features ``x`` (as given, not
    clipped), ``hid`` (H, hidden) with ``tanh`` at the clipped features and ``dlt`` (H, hidden)
    with the first-order extension's ``delta`` on the steps where a feature lies beyond the box
    (:func:`outside`; the other rows of ``dlt`` are left as they were and are not read).

    Beyond ``[-edge, edge]`` (scaled; ``inf``: nowhere) the network is its first-order Taylor
    extension at the nearest point ``c`` of the box: ``y(x) = y(c) + J(c) (x - c)``; value and
    gradient are continuous at the boundary.
    """
    rollout_steps(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge, U, x, hid, dlt, ypred)


def input_sequence(u_hist, u_fix, n_fix, U, horizon):
    """Inputs ``u(k-n_u), ..., u(k+horizon-1)`` as rows, shape (n_u + horizon, 2)."""
    future = [u_fix[i] if i < n_fix else U[min(i - n_fix, U.shape[0] - 1)] for i in range(horizon)]
    return np.vstack([u_hist[::-1], np.array(future).reshape(horizon, 2)])


def network_ref(w1, b1, w2, b2, x, edge=np.inf):
    """The network at features ``x`` (n_in,) with the first-order extension beyond
    ``[-edge, edge]``: returns ``(y, t, delta, inside)``, ``inside`` the mask of features within
    the box."""
    c = np.clip(x, -edge, edge)
    t = np.tanh(w1 @ c + b1)
    delta = w1 @ (x - c)
    return w2 @ (t + (1.0 - t**2) * delta) + b2, t, delta, np.abs(x) <= edge


def rollout_ref(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, U, horizon, edge=np.inf):
    """Predictions ``y(k+1..k+horizon)`` (horizon, 2), features (horizon, n_in), ``tanh`` at
    the clipped features (horizon, hidden); beyond ``[-edge, edge]`` the first-order extension
    (see :func:`rollout`)."""
    n_y, n_u = y_hist.shape[0], u_hist.shape[0]
    useq = input_sequence(u_hist, u_fix, n_fix, U, horizon)  # row n_u + i is u(k+i)
    ys = list(y_hist[::-1])  # ys[n_y - 1 + i] is y(k+i)
    feats, hids = [], []
    for j in range(horizon):
        y_lags = [ys[n_y - 1 + j + 1 - lag] for lag in range(1, n_y + 1)]
        u_lags = [useq[n_u + j + 1 - lag] for lag in range(1, n_u + 1)]
        x = np.concatenate(y_lags + u_lags)
        y, t, _, _ = network_ref(w1, b1, w2, b2, x, edge)
        ys.append(y)
        feats.append(x)
        hids.append(t)
    return np.array(ys[n_y:]), np.array(feats), np.array(hids)


def free_run(w1, b1, w2, b2, y0_s, u_s, n_u):
    """Free-run simulation by :func:`rollout`: outputs fed back from the first ``lag`` ones.

    Parameters
    ----------
    w1, b1, w2, b2 : ndarray
        The network (scaled units).
    y0_s : ndarray, shape (lag, 2)
        Outputs of samples ``0 ... lag - 1``, oldest first, scaled; ``lag >= n_y`` and
        ``lag >= n_u``.
    u_s : ndarray, shape (n, 2)
        Commands, scaled (``u(k)`` is applied after ``y(k)``).
    n_u : int
        Input lags.

    Returns
    -------
    ndarray, shape (n - lag, 2)
        Simulated outputs of samples ``lag ... n - 1``, scaled.
    """
    y0_s = np.asarray(y0_s, dtype=float)
    u_s = np.ascontiguousarray(u_s, dtype=float)
    lag, n = y0_s.shape[0], u_s.shape[0]
    n_y = (w1.shape[1] - 2 * n_u) // 2
    k = lag - 1  # the last given output is y(k); u(k), u(k+1), ... are the fixed inputs
    y_hist = np.ascontiguousarray(y0_s[::-1][:n_y])
    u_hist = np.zeros((n_u, 2))
    for i in range(n_u):
        if k - 1 - i >= 0:
            u_hist[i] = u_s[k - 1 - i]
    horizon = n - lag
    if horizon <= 0:
        return np.zeros((0, 2))
    x = np.zeros((horizon, w1.shape[1]))
    hid = np.zeros((horizon, w1.shape[0]))
    dlt = np.zeros((horizon, w1.shape[0]))
    ypred = np.zeros((horizon, 2))
    rollout(np.ascontiguousarray(w1), np.ascontiguousarray(b1), np.ascontiguousarray(w2),
            np.ascontiguousarray(b2), y_hist, u_hist, u_s[k:], n - k, np.inf, u_s[-1:], x, hid,
            dlt, ypred)
    return ypred
