"""Levenberg-Marquardt for nonlinear least squares, with adaptive damping in the manner of
MATLAB's ``trainlm`` and early stopping on a validation cost."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flexmpc.errors import InputError

__all__ = ["LMResult", "levenberg_marquardt", "normal_equations_from_jacobian"]

ResidualFn = Callable[[np.ndarray], np.ndarray]
ResidualJacobianFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
NormalEquationsFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def normal_equations_from_jacobian(residuals_jacobian: ResidualJacobianFn) -> NormalEquationsFn:
    """Wrap ``theta -> (r (m,), J (m, p))`` as ``theta -> (r, J'J (p, p), J'r (p,))``."""

    def normal_equations(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r, jac = residuals_jacobian(theta)
        return r, jac.T @ jac, jac.T @ r

    return normal_equations


@dataclass(frozen=True)
class LMResult:
    """Outcome of :func:`levenberg_marquardt`.

    Attributes
    ----------
    theta : ndarray, shape (p,)
        The returned parameters: those of the best validation cost if a validation cost was
        given, else the last accepted ones.
    cost : float
        Training cost ``sum(r**2)`` at ``theta``.
    val_cost : float or None
        Validation cost at ``theta``.
    iterations : int
        Iterations done (Jacobian evaluations).
    stop_reason : str
        ``"max_iter"``, ``"min_grad"``, ``"mu_max"``, ``"val_fail"`` or ``"zero_cost"``.
    mu : float
        Final damping.
    history : list of tuple
        Per iteration ``(cost, val_cost or nan, mu)``.
    time_s : float
        Wall time, s.
    """

    theta: np.ndarray
    cost: float
    val_cost: float | None
    iterations: int
    stop_reason: str
    mu: float
    history: list[tuple[float, float, float]] = field(default_factory=list)
    time_s: float = 0.0


def levenberg_marquardt(
    normal_equations: NormalEquationsFn,
    residuals: ResidualFn,
    theta0: np.ndarray,
    *,
    val_cost: Callable[[np.ndarray], float] | None = None,
    max_iter: int = 100,
    mu_init: float = 1e-3,
    mu_dec: float = 0.1,
    mu_inc: float = 10.0,
    mu_max: float = 1e10,
    min_grad: float = 1e-7,
    max_fail: int = 6,
    callback: Callable[[int, float, float | None, float], None] | None = None,
) -> LMResult:
    """Minimise ``sum(r(theta)**2)`` by Levenberg-Marquardt.

    Each iteration evaluates the residuals ``r`` and Jacobian ``J`` at ``theta`` and tries steps
    ``d = -(J'J + mu I)^-1 J'r``: a step that lowers the cost is taken and ``mu`` is multiplied by
    ``mu_dec``; otherwise ``mu`` is multiplied by ``mu_inc`` and the step recomputed (``trainlm``).
    With ``val_cost``, training stops after ``max_fail`` iterations in a row without a new best
    validation cost, and the parameters of the best validation cost are returned.

    Parameters
    ----------
    normal_equations : callable
        ``theta (p,) -> (r (m,), J'J (p, p), J'r (p,))`` with ``J = dr/dtheta``; see
        :func:`normal_equations_from_jacobian` to build it from a Jacobian.
    residuals : callable
        ``theta (p,) -> r (m,)`` (for trial steps).
    theta0 : ndarray, shape (p,)
        Initial parameters.
    val_cost : callable, optional
        ``theta (p,) -> float``, the validation cost.
    max_iter : int
        Most iterations (Jacobian evaluations).
    mu_init, mu_dec, mu_inc, mu_max : float
        Initial damping, its factors after a successful and a failed step, and its ceiling.
    min_grad : float
        Stop when ``||2 J'r||`` falls below this.
    max_fail : int
        Early-stopping patience, iterations.
    callback : callable, optional
        ``callback(iteration, cost, val_cost_or_None, mu)`` after each iteration.

    Returns
    -------
    LMResult
    """
    theta = np.array(theta0, dtype=float, copy=True)
    if theta.ndim != 1 or theta.size == 0 or not np.all(np.isfinite(theta)):
        raise InputError(f"theta0 must be a finite non-empty 1-D array, got shape {theta.shape}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 0:
        raise InputError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    if not (mu_init > 0 and 0 < mu_dec < 1 < mu_inc and mu_max > mu_init):
        raise InputError(
            "damping must satisfy mu_init > 0, 0 < mu_dec < 1 < mu_inc and mu_max > mu_init, got "
            f"mu_init={mu_init}, mu_dec={mu_dec}, mu_inc={mu_inc}, mu_max={mu_max}"
        )
    t0 = time.perf_counter()
    p = theta.size
    eye = np.eye(p)
    mu = float(mu_init)
    r = residuals(theta)
    cost = float(r @ r)
    best_val = val_cost(theta) if val_cost is not None else None
    best_theta, best_cost = theta.copy(), cost
    fails = 0
    history: list[tuple[float, float, float]] = []
    stop = "max_iter"
    it = 0
    while it < max_iter:
        if cost == 0.0:
            stop = "zero_cost"
            break
        r, jtj, jtr = normal_equations(theta)
        it += 1
        if np.linalg.norm(2.0 * jtr) < min_grad:
            stop = "min_grad"
            break
        accepted = False
        while mu <= mu_max:
            try:
                step = np.linalg.solve(jtj + mu * eye, -jtr)
            except np.linalg.LinAlgError:
                mu *= mu_inc
                continue
            trial = theta + step
            r_trial = residuals(trial)
            c_trial = float(r_trial @ r_trial)
            if np.isfinite(c_trial) and c_trial < cost:
                theta, cost = trial, c_trial
                mu *= mu_dec
                accepted = True
                break
            mu *= mu_inc
        if not accepted:
            stop = "mu_max"
            break
        v = None
        if val_cost is not None:
            v = float(val_cost(theta))
            assert best_val is not None
            if v < best_val:
                best_val, best_theta, best_cost, fails = v, theta.copy(), cost, 0
            else:
                fails += 1
        else:
            best_theta, best_cost = theta.copy(), cost
        history.append((cost, np.nan if v is None else v, mu))
        if callback is not None:
            callback(it, cost, v, mu)
        if val_cost is not None and fails >= max_fail:
            stop = "val_fail"
            break
    if val_cost is None:
        best_theta, best_cost = theta, cost
    return LMResult(
        theta=best_theta,
        cost=float(best_cost),
        val_cost=None if best_val is None else float(best_val),
        iterations=it,
        stop_reason=stop,
        mu=mu,
        history=history,
        time_s=time.perf_counter() - t0,
    )
