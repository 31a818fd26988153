"""Plain-numpy reference of the twin's dynamics and period step.

Written independently of the numba kernel in :mod:`flexmpc.plant.dynamics` (vectorised over the
contact strips rather than looped), so that the tests that hold the two equal to 1e-9 N check the
physics twice.  Also used by :mod:`flexmpc.plant.equilibrium` for the static solution.
"""

from __future__ import annotations

import numpy as np

from flexmpc.plant import layout as L

__all__ = ["strip_forces", "derivative", "step_period"]


def runout_mm(theta_p: float, theta_i: float, xi: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Runout of the roller surfaces at each strip, mm (positive opens the gap).

    Parameters
    ----------
    theta_p, theta_i : float
        Print- and impression-roller angles, rad.
    xi : ndarray, shape (n_strips,)
        Normalised strip position across the width, -1 (inner edge) .. 1 (outer edge).
    c : ndarray, shape (N_CONST,)
        Constants.
    """
    common = (
        c[L.C_E1] * np.sin(theta_p + c[L.C_PH1])
        + c[L.C_E2] * np.sin(2.0 * theta_p + c[L.C_PH2])
        + c[L.C_EI] * np.sin(theta_i + c[L.C_PHI])
    )
    return common + xi * c[L.C_ET] * np.sin(theta_p + c[L.C_PHT])


def _runout_rate(theta_p, theta_i, dthp, dthi, xi, c):
    common = dthp * (
        c[L.C_E1] * np.cos(theta_p + c[L.C_PH1])
        + 2.0 * c[L.C_E2] * np.cos(2.0 * theta_p + c[L.C_PH2])
    ) + dthi * c[L.C_EI] * np.cos(theta_i + c[L.C_PHI])
    return common + xi * dthp * c[L.C_ET] * np.cos(theta_p + c[L.C_PHT])


def strip_forces(
    delta_mm: np.ndarray, rate_mm_per_s: np.ndarray, q_N: np.ndarray, ks: float, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Contact force of each strip and the rate of its viscoelastic over-stress.

    Parameters
    ----------
    delta_mm, rate_mm_per_s : ndarray, shape (n_strips,)
        Indentation (mm) and its rate (mm/s).
    q_N : ndarray, shape (n_strips,)
        Viscoelastic over-stress, N.
    ks : float
        Strip stiffness, N/mm^n.
    c : ndarray
        Constants.

    Returns
    -------
    force_N, dq_N_per_s : ndarray, shape (n_strips,)
    """
    n = c[L.C_N]
    touching = delta_mm > 0.0
    dpos = np.where(touching, delta_mm, 0.0)
    fe = ks * dpos**n
    dfe = np.where(touching, n * ks * np.power(np.where(touching, dpos, 1.0), n - 1.0), 0.0)
    cz = c[L.C_CZ] * np.sqrt(dpos / c[L.C_DREF])
    force = np.where(touching, np.maximum(fe + q_N + cz * rate_mm_per_s, 0.0), 0.0)
    dq = -q_N / c[L.C_TAUV] + np.where(touching, c[L.C_BETA] * dfe * rate_mm_per_s, 0.0)
    return force, dq


def derivative(
    s: np.ndarray, tau: float, u: np.ndarray, i0: np.ndarray, c: np.ndarray, xs: np.ndarray,
    d: np.ndarray,
) -> tuple[np.ndarray, float, float]:
    """Derivative of the state and the two lever-rule contact reactions (N); see the kernel."""
    n = xs.shape[0]
    w = L.Q0 + n
    y = s[[L.Y1, L.Y2]]
    v = s[[L.V1, L.V2]]
    dtheta = c[L.C_THETA0] + c[L.C_DRIFT] * s[w + L.TIME]
    current = c[L.C_G] * u + (i0 - c[L.C_G] * u) * np.exp(-tau / c[L.C_TAU_A])
    kt = np.array([c[L.C_KT1], c[L.C_KT2]])
    fa = kt * (1.0 - c[L.C_KAPPA] * y**2) * (1.0 + c[L.C_ALPHA_T] * dtheta) * current
    ff = c[L.C_KF] * y * (1.0 + (y / c[L.C_YS]) ** 2) + c[L.C_CF] * v
    over = np.abs(y) - c[L.C_RANGE]
    ff = ff + np.where(over > 0.0, c[L.C_KSTOP] * np.sign(y) * over, 0.0)

    v_u = c[L.C_RW] * s[w + L.OMEGA_U]
    thp, thi = s[w + L.THETA_P], s[w + L.THETA_I]
    dthp = v_u * 1000.0 / c[L.C_RP]
    dthi = v_u * 1000.0 / c[L.C_RI]
    lam = xs / c[L.C_LA]
    xi = (xs - c[L.C_XC]) / c[L.C_HALFW]
    gap = c[L.C_GAP1] + (c[L.C_GAP2] - c[L.C_GAP1]) * lam
    delta = y[0] + (y[1] - y[0]) * lam - gap - runout_mm(thp, thi, xi, c)
    ddelta = v[0] + (v[1] - v[0]) * lam - _runout_rate(thp, thi, dthp, dthi, xi, c)
    ks = c[L.C_KS0] * (1.0 + c[L.C_ALPHA_E] * dtheta)
    fs, dq = strip_forces(delta, ddelta, s[L.Q0 : L.Q0 + n], ks, c)
    fc = np.array([np.sum(fs * (1.0 - lam)), np.sum(fs * lam)])
    minv = np.array([[c[L.C_MI11], c[L.C_MI12]], [c[L.C_MI12], c[L.C_MI22]]])
    acc = 1000.0 * minv @ (fa - ff - fc)

    ds = np.zeros_like(s)
    ds[[L.Y1, L.Y2]] = v
    ds[[L.V1, L.V2]] = acc
    ds[L.Q0 : L.Q0 + n] = dq

    tension = s[w + L.TENSION]
    omega_r = s[w + L.OMEGA_R]
    v_r = omega_r * (c[L.C_RW] + c[L.C_ER] * np.sin(s[w + L.THETA_R] + c[L.C_PHR]))
    ds[w + L.TENSION] = (c[L.C_AE] * (v_r - v_u) - tension * v_r) / c[L.C_LSPAN]
    ev = c[L.C_VREF] - v_u
    tau_u = -c[L.C_RW] * c[L.C_TREF] + c[L.C_KPV] * ev + s[w + L.INT_V]
    ds[w + L.INT_V] = c[L.C_KIV] * ev
    ds[w + L.OMEGA_U] = (c[L.C_RW] * tension - c[L.C_BW] * s[w + L.OMEGA_U] + tau_u) / c[L.C_JW]
    et = c[L.C_TREF] - tension - d[L.D_TENSION_NOISE]
    tau_r = (
        c[L.C_RW] * c[L.C_TREF] + c[L.C_KPT] * et + s[w + L.INT_T] - c[L.C_KDT] * (v_r - v_u)
    ) + d[L.D_REWIND_TORQUE]
    ds[w + L.INT_T] = c[L.C_KIT] * et
    ds[w + L.OMEGA_R] = (-c[L.C_RW] * tension - c[L.C_BW] * omega_r + tau_r) / c[L.C_JW]
    ds[w + L.THETA_P] = dthp
    ds[w + L.THETA_I] = dthi
    ds[w + L.THETA_R] = omega_r
    ds[w + L.TIME] = 1.0
    return ds, float(fc[0]), float(fc[1])


def step_period(
    s: np.ndarray, u: np.ndarray, c: np.ndarray, xs: np.ndarray, d: np.ndarray, n_sub: int,
    period_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One control period (RK4, ``n_sub`` sub-steps); returns the new state and the outputs
    (mean reactions N, mean tension N, largest end displacement mm), without touching ``s``."""
    s = np.array(s, dtype=float)
    i0 = s[[L.I1, L.I2]].copy()
    h = period_s / n_sub
    w = s.shape[0] - L.N_WEB
    acc = np.zeros(3)
    max_y = float(np.max(np.abs(s[[L.Y1, L.Y2]])))
    for j in range(n_sub):
        tau = j * h
        k1, a1, b1 = derivative(s, tau, u, i0, c, xs, d)
        s2 = s + 0.5 * h * k1
        k2, a2, b2 = derivative(s2, tau + 0.5 * h, u, i0, c, xs, d)
        s3 = s + 0.5 * h * k2
        k3, a3, b3 = derivative(s3, tau + 0.5 * h, u, i0, c, xs, d)
        s4 = s + h * k3
        k4, a4, b4 = derivative(s4, tau + h, u, i0, c, xs, d)
        tens = (s[w + L.TENSION], s2[w + L.TENSION], s3[w + L.TENSION], s4[w + L.TENSION])
        acc += np.array(
            [
                (a1 + 2 * a2 + 2 * a3 + a4) / 6.0,
                (b1 + 2 * b2 + 2 * b3 + b4) / 6.0,
                (tens[0] + 2 * tens[1] + 2 * tens[2] + tens[3]) / 6.0,
            ]
        )
        s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        max_y = max(max_y, float(np.max(np.abs(s[[L.Y1, L.Y2]]))))
    gu = c[L.C_G] * u
    s[[L.I1, L.I2]] = gu + (i0 - gu) * np.exp(-period_s / c[L.C_TAU_A])
    out = np.empty(L.N_OUT)
    out[:3] = acc / n_sub
    out[L.O_MAX_ABS_Y] = max_y
    return s, out
