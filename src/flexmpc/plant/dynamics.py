"""The twin's continuous-time dynamics and its RK4 sub-step integration, compiled with numba.

:func:`step_period` advances the state by one control period with the command held (zero-order
hold).  The plain-numpy reference of the same step is :func:`flexmpc.plant.reference.step_period`;
the test suite holds the two equal to 1e-9 N.  Index names are in :mod:`flexmpc.plant.layout`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from flexmpc.plant.layout import (
    C_AE,
    C_ALPHA_E,
    C_ALPHA_T,
    C_BETA,
    C_BW,
    C_CF,
    C_CZ,
    C_DREF,
    C_DRIFT,
    C_E1,
    C_E2,
    C_EI,
    C_ER,
    C_ET,
    C_G,
    C_GAP1,
    C_GAP2,
    C_HALFW,
    C_JW,
    C_KAPPA,
    C_KDT,
    C_KF,
    C_KIT,
    C_KIV,
    C_KPT,
    C_KPV,
    C_KS0,
    C_KSTOP,
    C_KT1,
    C_KT2,
    C_LA,
    C_LSPAN,
    C_MI11,
    C_MI12,
    C_MI22,
    C_N,
    C_PH1,
    C_PH2,
    C_PHI,
    C_PHR,
    C_PHT,
    C_RANGE,
    C_RI,
    C_RP,
    C_RW,
    C_TAU_A,
    C_TAUV,
    C_THETA0,
    C_TREF,
    C_VREF,
    C_XC,
    C_YS,
    D_REWIND_TORQUE,
    D_TENSION_NOISE,
    I1,
    I2,
    INT_T,
    INT_V,
    O_MAX_ABS_Y,
    O_R1,
    O_R2,
    O_TENSION,
    OMEGA_R,
    OMEGA_U,
    Q0,
    TENSION,
    THETA_I,
    THETA_P,
    THETA_R,
    TIME,
    V1,
    V2,
    Y1,
    Y2,
)

__all__ = ["step_period", "derivative"]


@numba.njit(cache=True)
def derivative(s, tau, u, i0, c, xs, d, ds):  # pragma: no cover - compiled
    """Time derivative of the state ``s`` at ``tau`` seconds into the period.

    Parameters
    ----------
    s : ndarray, shape (n_state,)
        State (layout in :mod:`flexmpc.plant.layout`).
    tau : float
        Time since the start of the control period, s.
    u : ndarray, shape (2,)
        Held command voltages, V.
    i0 : ndarray, shape (2,)
        Coil currents at the start of the period, A (the current loop is solved exactly).
    c : ndarray, shape (N_CONST,)
        Constants.
    xs : ndarray, shape (n_strips,)
        Strip centre positions from the inner end, mm.
    d : ndarray, shape (N_DIST,)
        Disturbances held over the period (tension-sensor noise N, rewind torque ripple N m).
    ds : ndarray, shape (n_state,)
        Output: the derivative.

    Returns
    -------
    (float, float)
        Contact reactions on the inner and outer load cell by the lever rule, N.
    """
    n = xs.shape[0]
    w = Q0 + n
    y1 = s[Y1]
    y2 = s[Y2]
    v1 = s[V1]
    v2 = s[V2]
    t_abs = s[w + TIME]
    dtheta = c[C_THETA0] + c[C_DRIFT] * t_abs
    # amplifier current loop, exact first-order response to the held command
    decay = math.exp(-tau / c[C_TAU_A])
    ia1 = c[C_G] * u[0] + (i0[0] - c[C_G] * u[0]) * decay
    ia2 = c[C_G] * u[1] + (i0[1] - c[C_G] * u[1]) * decay
    mag = 1.0 + c[C_ALPHA_T] * dtheta
    fa1 = c[C_KT1] * (1.0 - c[C_KAPPA] * y1 * y1) * mag * ia1
    fa2 = c[C_KT2] * (1.0 - c[C_KAPPA] * y2 * y2) * mag * ia2
    # flexures with mild stiffening and a hard stop beyond the range
    ys = c[C_YS]
    ff1 = c[C_KF] * y1 * (1.0 + (y1 / ys) * (y1 / ys)) + c[C_CF] * v1
    ff2 = c[C_KF] * y2 * (1.0 + (y2 / ys) * (y2 / ys)) + c[C_CF] * v2
    rng = c[C_RANGE]
    if y1 > rng:
        ff1 += c[C_KSTOP] * (y1 - rng)
    elif y1 < -rng:
        ff1 += c[C_KSTOP] * (y1 + rng)
    if y2 > rng:
        ff2 += c[C_KSTOP] * (y2 - rng)
    elif y2 < -rng:
        ff2 += c[C_KSTOP] * (y2 + rng)
    # web speed, roller angles and the runout
    v_u = c[C_RW] * s[w + OMEGA_U]
    thp = s[w + THETA_P]
    thi = s[w + THETA_I]
    dthp = v_u * 1000.0 / c[C_RP]
    dthi = v_u * 1000.0 / c[C_RI]
    r_common = c[C_E1] * math.sin(thp + c[C_PH1]) + c[C_E2] * math.sin(2.0 * thp + c[C_PH2])
    r_common += c[C_EI] * math.sin(thi + c[C_PHI])
    dr_common = dthp * (
        c[C_E1] * math.cos(thp + c[C_PH1]) + 2.0 * c[C_E2] * math.cos(2.0 * thp + c[C_PH2])
    )
    dr_common += dthi * c[C_EI] * math.cos(thi + c[C_PHI])
    r_tilt = c[C_ET] * math.sin(thp + c[C_PHT])
    dr_tilt = dthp * c[C_ET] * math.cos(thp + c[C_PHT])
    # strip contact
    ks = c[C_KS0] * (1.0 + c[C_ALPHA_E] * dtheta)
    nexp = c[C_N]
    la = c[C_LA]
    inv_sqrt_dref = 1.0 / math.sqrt(c[C_DREF])
    fc1 = 0.0
    fc2 = 0.0
    for k in range(n):
        lam = xs[k] / la
        xi = (xs[k] - c[C_XC]) / c[C_HALFW]
        delta = (
            y1 + (y2 - y1) * lam - (c[C_GAP1] + (c[C_GAP2] - c[C_GAP1]) * lam)
            - r_common - xi * r_tilt
        )
        ddelta = v1 + (v2 - v1) * lam - dr_common - xi * dr_tilt
        q = s[Q0 + k]
        if delta > 0.0:
            sq = math.sqrt(delta)
            if nexp == 1.5:
                fe = ks * delta * sq
                dfe = 1.5 * ks * sq
            else:
                fe = ks * delta**nexp
                dfe = nexp * ks * delta ** (nexp - 1.0)
            cz = c[C_CZ] * sq * inv_sqrt_dref
            fs = fe + q + cz * ddelta
            if fs < 0.0:
                fs = 0.0
            ds[Q0 + k] = -q / c[C_TAUV] + c[C_BETA] * dfe * ddelta
        else:
            fs = 0.0
            ds[Q0 + k] = -q / c[C_TAUV]
        fc1 += fs * (1.0 - lam)
        fc2 += fs * lam
    # rigid roller coupling both ends; accelerations in mm/s^2
    f1 = fa1 - ff1 - fc1
    f2 = fa2 - ff2 - fc2
    ds[Y1] = v1
    ds[Y2] = v2
    ds[V1] = 1000.0 * (c[C_MI11] * f1 + c[C_MI12] * f2)
    ds[V2] = 1000.0 * (c[C_MI12] * f1 + c[C_MI22] * f2)
    ds[I1] = 0.0
    ds[I2] = 0.0
    # web transport: one span, unwind in speed control, rewind in torque (tension) control
    tension = s[w + TENSION]
    thr = s[w + THETA_R]
    omega_r = s[w + OMEGA_R]
    v_r = omega_r * (c[C_RW] + c[C_ER] * math.sin(thr + c[C_PHR]))
    ds[w + TENSION] = c[C_AE] / c[C_LSPAN] * (v_r - v_u) - tension * v_r / c[C_LSPAN]
    ev = c[C_VREF] - v_u
    tau_u = -c[C_RW] * c[C_TREF] + c[C_KPV] * ev + s[w + INT_V]
    ds[w + INT_V] = c[C_KIV] * ev
    ds[w + OMEGA_U] = (c[C_RW] * tension - c[C_BW] * s[w + OMEGA_U] + tau_u) / c[C_JW]
    et = c[C_TREF] - (tension + d[D_TENSION_NOISE])
    tau_r = c[C_RW] * c[C_TREF] + c[C_KPT] * et + s[w + INT_T] - c[C_KDT] * (v_r - v_u)
    tau_r += d[D_REWIND_TORQUE]
    ds[w + INT_T] = c[C_KIT] * et
    ds[w + OMEGA_R] = (-c[C_RW] * tension - c[C_BW] * omega_r + tau_r) / c[C_JW]
    ds[w + THETA_P] = dthp
    ds[w + THETA_I] = dthi
    ds[w + THETA_R] = omega_r
    ds[w + TIME] = 1.0
    return fc1, fc2


@numba.njit(cache=True)
def step_period(s, u, c, xs, d, n_sub, period_s, work, out):  # pragma: no cover - compiled
    """Advance ``s`` in place by one control period with RK4 sub-steps.

    Parameters
    ----------
    s : ndarray, shape (n_state,)
        State, updated in place.
    u : ndarray, shape (2,)
        Command voltages held over the period, V.
    c, xs, d
        Constants, strip positions (mm) and per-period disturbances (see :func:`derivative`).
    n_sub : int
        Number of RK4 sub-steps per period.
    period_s : float
        Control period, s.
    work : ndarray, shape (6, n_state)
        Preallocated workspace.
    out : ndarray, shape (N_OUT,)
        Output: the period means of the two contact reactions (N) and of the tension (N), and the
        largest end displacement magnitude reached (mm).
    """
    h = period_s / n_sub
    i0 = np.empty(2)
    i0[0] = s[I1]
    i0[1] = s[I2]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    m = s.shape[0]
    w = m - 9
    sum_r1 = 0.0
    sum_r2 = 0.0
    sum_t = 0.0
    max_y = max(abs(s[Y1]), abs(s[Y2]))
    for j in range(n_sub):
        tau = j * h
        a1, b1 = derivative(s, tau, u, i0, c, xs, d, k1)
        t1 = s[w + TENSION]
        for i in range(m):
            tmp[i] = s[i] + 0.5 * h * k1[i]
        a2, b2 = derivative(tmp, tau + 0.5 * h, u, i0, c, xs, d, k2)
        t2 = tmp[w + TENSION]
        for i in range(m):
            tmp[i] = s[i] + 0.5 * h * k2[i]
        a3, b3 = derivative(tmp, tau + 0.5 * h, u, i0, c, xs, d, k3)
        t3 = tmp[w + TENSION]
        for i in range(m):
            tmp[i] = s[i] + h * k3[i]
        a4, b4 = derivative(tmp, tau + h, u, i0, c, xs, d, k4)
        t4 = tmp[w + TENSION]
        for i in range(m):
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        sum_r1 += (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
        sum_r2 += (b1 + 2.0 * b2 + 2.0 * b3 + b4) / 6.0
        sum_t += (t1 + 2.0 * t2 + 2.0 * t3 + t4) / 6.0
        ay = max(abs(s[Y1]), abs(s[Y2]))
        if ay > max_y:
            max_y = ay
    decay = math.exp(-period_s / c[C_TAU_A])
    s[I1] = c[C_G] * u[0] + (i0[0] - c[C_G] * u[0]) * decay
    s[I2] = c[C_G] * u[1] + (i0[1] - c[C_G] * u[1]) * decay
    out[O_R1] = sum_r1 / n_sub
    out[O_R2] = sum_r2 / n_sub
    out[O_TENSION] = sum_t / n_sub
    out[O_MAX_ABS_Y] = max_y
