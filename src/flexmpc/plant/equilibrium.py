"""Static equilibrium of the twin and the calibration of its misalignment gaps."""

from __future__ import annotations

import numpy as np

from flexmpc.plant import layout as L
from flexmpc.plant.reference import derivative

__all__ = ["static_equilibrium", "calibrate_misalignment_mm"]


def static_equilibrium(
    s: np.ndarray, u_V: np.ndarray, c: np.ndarray, xs: np.ndarray, *, tol_N: float = 1e-10
) -> np.ndarray:
    """State at rest under the held command ``u_V``: currents settled, over-stress relaxed, and the
    end displacements that balance actuator, flexure and contact forces (Newton's method).

    Parameters
    ----------
    s : ndarray, shape (n_state,)
        Template state: its web-transport part and angles are kept.
    u_V : ndarray, shape (2,)
        Command, V.
    c, xs
        Constants and strip positions (mm).

    Returns
    -------
    ndarray, shape (n_state,)
        The equilibrium state.

    Raises
    ------
    RuntimeError
        If Newton's method does not converge (e.g. a command that drives an end past its stop).
    """
    s = np.array(s, dtype=float)
    n = xs.shape[0]
    s[[L.V1, L.V2]] = 0.0
    s[L.Q0 : L.Q0 + n] = 0.0
    s[[L.I1, L.I2]] = c[L.C_G] * np.asarray(u_V, dtype=float)
    d = np.zeros(L.N_DIST)
    w = L.Q0 + n
    # web at rest on its set points: no speed error, steady strain, settled integrators
    tref, vref, rw = c[L.C_TREF], c[L.C_VREF], c[L.C_RW]
    v_r = vref * c[L.C_AE] / (c[L.C_AE] - tref)
    s[w + L.TENSION] = tref
    s[w + L.OMEGA_U] = vref / rw
    s[w + L.OMEGA_R] = v_r / rw
    s[w + L.INT_V] = c[L.C_BW] * s[w + L.OMEGA_U]
    s[w + L.INT_T] = c[L.C_BW] * s[w + L.OMEGA_R] + c[L.C_KDT] * (v_r - vref)

    def residual(y: np.ndarray) -> np.ndarray:
        trial = s.copy()
        trial[[L.Y1, L.Y2]] = y
        ds, _, _ = derivative(trial, 1e3, u_V, trial[[L.I1, L.I2]], c, xs, d)
        return ds[[L.V1, L.V2]] / 1000.0  # = M^-1 (net force), 1/kg * N

    minv = np.array([[c[L.C_MI11], c[L.C_MI12]], [c[L.C_MI12], c[L.C_MI22]]])
    mass = np.linalg.inv(minv)
    y = np.array([c[L.C_GAP1], c[L.C_GAP2]]) + 0.1
    for _ in range(100):
        f = mass @ residual(y)
        if np.max(np.abs(f)) < tol_N:
            break
        jac = np.empty((2, 2))
        h = 1e-7
        for k in range(2):
            yp = y.copy()
            yp[k] += h
            jac[:, k] = (mass @ residual(yp) - f) / h
        step = np.linalg.solve(jac, -f)
        step = np.clip(step, -0.5, 0.5)
        y = y + step
    else:
        raise RuntimeError(f"static equilibrium did not converge for u_V = {list(u_V)}")
    s[[L.Y1, L.Y2]] = y
    return s


def calibrate_misalignment_mm(params, u_V=(4.75, 1.0), force_N=13.0) -> tuple[float, float]:
    """Gaps (inner, outer) that make ``u_V`` give ``force_N`` at both load cells on the
    disturbance-free twin (closed form: the indentation is then uniform across the width).

    Parameters
    ----------
    params : PlantParams
        The other parameters.
    u_V : (float, float)
        Calibration command, V.
    force_N : float
        Target force at each end, N.
    """
    p = params
    kt = p.vca_force_constant_N_per_A * p.amplifier_gain_A_per_V
    dw = p.contact_width_mm / p.n_strips
    ks = 4.0 / 3.0 * p.stamp_modulus_MPa / p.stamp_thickness_mm * np.sqrt(
        2.0 * p.print_roller_radius_mm
    ) * dw
    delta0 = (2.0 * force_N / (p.n_strips * ks)) ** (1.0 / p.contact_exponent)
    gaps = []
    for k in range(2):
        fa0 = kt * p.vca_coil_factor[k] * u_V[k]
        y = 0.0
        for _ in range(100):  # solve k_f y (1 + (y/ys)^2) = fa0 (1 - kappa y^2) - F
            g = (
                p.flexure_stiffness_N_per_mm * y * (1 + (y / p.flexure_stiffening_length_mm) ** 2)
                - fa0 * (1 - p.vca_stroke_loss_per_mm2 * y * y)
                + force_N
            )
            dg = p.flexure_stiffness_N_per_mm * (
                1 + 3 * (y / p.flexure_stiffening_length_mm) ** 2
            ) + 2 * fa0 * p.vca_stroke_loss_per_mm2 * y
            y -= g / dg
        gaps.append(float(y - delta0))
    return gaps[0], gaps[1]
