"""Multi-output support vector regression (MSVR) by iteratively reweighted least squares.

One epsilon-insensitive loss over the *norm* of the output error vector (Pérez-Cruz et al.,
"Multi-dimensional function approximation and regression estimation", ICANN 2002; the MSVR of
the paper's reference [29], Sánchez-Fernández et al., IEEE Trans. Signal Process. 2004):

    L_p(beta) = 1/2 sum_j beta_j' K beta_j + C sum_i L(u_i),
    u_i = ||y_i - K_i beta||,   L(u) = 0 for u < eps, (u - eps)**2 otherwise,

minimised by IRLS with a backtracking step, as in the authors' reference algorithm: with the
weights ``a_i = 2 C (u_i - eps) / u_i`` on the samples outside the tube, each step solves
``(K_SS + diag(1 / a_S)) beta_S = y_S``.  For ``eps = 0`` this is kernel ridge regression,
``beta = (K + I / (2 C))^-1 y``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexmpc.errors import InputError

__all__ = ["MsvrResult", "msvr_fit", "rbf_kernel"]


def rbf_kernel(a: np.ndarray, b: np.ndarray, sigma: float) -> np.ndarray:
    """``exp(-||a_i - b_j||**2 / (2 sigma**2))``, shape (len(a), len(b))."""
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return np.exp(-np.maximum(d2, 0.0) / (2.0 * sigma**2))


@dataclass(frozen=True)
class MsvrResult:
    """Coefficients and diagnostics of :func:`msvr_fit`.

    Attributes
    ----------
    beta : ndarray, shape (n, n_out)
        Kernel expansion coefficients.
    n_support : int
        Samples with ``u_i >= eps`` at the end.
    iterations : int
    objective : list of float
        ``L_p`` per iteration (non-increasing).
    """

    beta: np.ndarray
    n_support: int
    iterations: int
    objective: list[float]


def _objective(beta: np.ndarray, k: np.ndarray, y: np.ndarray, c: float, eps: float):
    kb = k @ beta
    e = y - kb
    u = np.sqrt((e * e).sum(1))
    loss = np.where(u >= eps, (u - eps) ** 2, 0.0)
    return 0.5 * float(np.sum(beta * kb)) + c * float(loss.sum()), u


def msvr_fit(
    k: np.ndarray, y: np.ndarray, *, c: float, eps: float, tol: float = 1e-4, max_iter: int = 100
) -> MsvrResult:
    """Solve the MSVR problem for a kernel matrix ``k`` and targets ``y``.

    Parameters
    ----------
    k : ndarray, shape (n, n)
        Kernel matrix of the training inputs.
    y : ndarray, shape (n, n_out)
        Targets.
    c : float
        Penalty of the loss (> 0).
    eps : float
        Insensitivity radius on the error norm (>= 0), in the units of ``y``.
    tol : float
        Stop when the relative decrease of ``L_p`` is below ``tol``.
    max_iter : int

    Returns
    -------
    MsvrResult
    """
    n = k.shape[0]
    if k.shape != (n, n) or y.ndim != 2 or y.shape[0] != n:
        raise InputError(f"k must be (n, n) and y (n, n_out), got {k.shape} and {y.shape}")
    if not (c > 0 and eps >= 0):
        raise InputError(f"c must be > 0 and eps >= 0, got c={c}, eps={eps}")
    beta = np.zeros_like(y, dtype=float)
    lp, u = _objective(beta, k, y, c, eps)
    history = [lp]
    it = 0
    while it < max_iter:
        it += 1
        active = np.flatnonzero(u >= eps)
        cand = np.zeros_like(beta)  # with no sample outside the tube, the step is toward 0
        if active.size > 0:
            a = 2.0 * c * (u[active] - eps) / u[active]
            m = k[np.ix_(active, active)] + np.diag(1.0 / a)
            try:
                cand[active] = np.linalg.solve(m, y[active])
            except np.linalg.LinAlgError:
                cand[active] = np.linalg.lstsq(m, y[active], rcond=None)[0]
        new_lp, new_u = _objective(cand, k, y, c, eps)
        eta = 1.0
        while new_lp > lp and eta > 1e-16:
            eta /= 10.0
            step = beta + eta * (cand - beta)
            new_lp, new_u = _objective(step, k, y, c, eps)
            if new_lp <= lp:
                cand = step
        if new_lp > lp:
            break
        beta, rel = cand, (lp - new_lp) / max(lp, 1e-300)
        lp, u = new_lp, new_u
        history.append(lp)
        if rel < tol:
            break
    return MsvrResult(beta=beta, n_support=int(np.sum(u >= eps)), iterations=it, objective=history)
