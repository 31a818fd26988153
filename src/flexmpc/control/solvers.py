"""Solvers of the NN-MPC problem: one interface, ``solve(problem, data, plan)``.

Each solver owns its :class:`~flexmpc.control.kernels.Workspace` and calls one compiled kernel
of :mod:`flexmpc.control.kernels`; the plan (M, 2, scaled, as the network sees it) is improved
in place.  After ``solve`` the workspace holds the rollout of the returned plan (``ypred``,
``x``).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from flexmpc.control import kernels as K
from flexmpc.control.problem import (
    AL_MULTIPLIER_BOUND,
    ARMIJO_MAX_BACKTRACKS,
    ARMIJO_SUFFICIENT_DECREASE,
    GN_INITIAL_DAMPING,
    MPCProblem,
    PeriodData,
)

__all__ = [
    "SolveResult",
    "Solver",
    "GradientDescent",
    "GaussNewton",
    "AugmentedLagrangian",
    "MinMax",
]


class SolveResult(NamedTuple):
    """What a solver reports: the cost reached, its iterations, and the terminal-constraint
    residual (max |r - y| over the constrained rows, scaled; nan without a constraint)."""

    cost: float
    iterations: int
    terminal_residual: float = float("nan")


class Solver(Protocol):
    """A solver of the NN-MPC problem."""

    workspace: K.Workspace

    def solve(self, problem: MPCProblem, data: PeriodData, plan: np.ndarray) -> SolveResult:
        """Improve ``plan`` (M, 2) in place on this period's ``data``."""
        ...

    def reset(self) -> None:
        """Forget any state carried between periods."""
        ...


def _workspace(problem: MPCProblem) -> K.Workspace:
    w = problem.weights
    return K.Workspace(w.hidden, w.n_y, w.n_u, problem.horizon_steps,
                       problem.control_horizon_steps)


class GradientDescent:
    """Projected gradient descent (5)-(6), the paper's solver: ``iterations`` steps of rate
    ``eta``, stopping once no input moves more than ``tolerance``; with ``line_search`` each
    step is backtracked from ``eta`` until the cost falls enough (Armijo), so the step suits the
    local curvature."""

    def __init__(self, problem: MPCProblem, *, eta: float, iterations: int, tolerance: float,
                 line_search: bool = False):
        self.eta, self.iterations, self.tolerance = float(eta), int(iterations), float(tolerance)
        self.line_search = bool(line_search)
        self.workspace = _workspace(problem)

    def reset(self) -> None:
        pass

    def solve(self, problem: MPCProblem, data: PeriodData, plan: np.ndarray) -> SolveResult:
        ws = self.workspace
        if self.line_search:
            cost, it = K.solve_gd_armijo(
                data.w1, data.b1, data.w2, data.b2, data.y_hist, data.u_hist, data.u_fix,
                data.n_fix, data.edge, plan, data.target, data.weight, data.lam, data.u_prev,
                data.u_lo, data.u_hi, self.iterations, self.eta, self.tolerance,
                ARMIJO_MAX_BACKTRACKS, ARMIJO_SUFFICIENT_DECREASE, ws.grad, ws.trial, ws.x,
                ws.hid, ws.dlt, ws.gy, ws.ypred,
            )
            return SolveResult(cost, it)
        cost, it = K.solve_gd(
            data.w1, data.b1, data.w2, data.b2, data.y_hist, data.u_hist, data.u_fix,
            data.n_fix, data.edge, plan, data.target, data.weight, data.lam, data.u_prev, data.u_lo,
            data.u_hi, self.iterations, self.eta, self.tolerance, ws.grad, ws.x, ws.hid, ws.dlt,
            ws.gy, ws.ypred,
        )
        return SolveResult(cost, it)


class GaussNewton:
    """Projected Levenberg-Marquardt on the sum of squares (4): at most ``iterations``
    iterations from damping :data:`~flexmpc.control.problem.GN_INITIAL_DAMPING`; with the
    problem's ``late_weight`` also over the late scenario (one period more delay), and with its
    true-force terms the force behind the sensor
    (:func:`~flexmpc.control.kernels.solve_gn_true_force`)."""

    def __init__(self, problem: MPCProblem, *, iterations: int, tolerance: float,
                 initial_damping: float = GN_INITIAL_DAMPING):
        self.iterations, self.tolerance = int(iterations), float(tolerance)
        self.initial_damping = float(initial_damping)
        self.workspace = _workspace(problem)

    def reset(self) -> None:
        pass

    def solve(self, problem: MPCProblem, data: PeriodData, plan: np.ndarray) -> SolveResult:
        ws = self.workspace
        cost, it = K.solve_gn_true_force(
            data.w1, data.b1, data.w2, data.b2, data.y_hist, data.u_hist, data.u_fix,
            data.n_fix, data.edge, plan, data.target, data.weight, data.lam, data.u_prev, data.u_lo,
            data.u_hi, self.iterations, self.initial_damping, self.tolerance, ws.x, ws.hid,
            ws.dlt, ws.ypred, ws.sens, ws.dx, ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step, ws.trial,
            data.u_hist_late, data.u_fix_late, data.n_fix_late, data.late_weight, ws.x_late,
            ws.hid_late, ws.dlt_late, ws.ypred_late, ws.sens_late, *data.true_force_args(),
            ws.force, ws.os_sign, ws.os_eps, ws.dforce,
        )
        return SolveResult(cost, it)


class AugmentedLagrangian:
    """The terminal constraint (14) by an augmented Lagrangian around gradient descent (with
    ``line_search``, its Armijo form).

    ``outer_iterations`` multiplier updates per period, ``iterations`` split among them, penalty
    ``rho``; the multipliers are warm-started from the previous period, bounded by
    :data:`~flexmpc.control.problem.AL_MULTIPLIER_BOUND`.
    """

    def __init__(self, problem: MPCProblem, *, eta: float, iterations: int,
                 outer_iterations: int, penalty: float, line_search: bool = False):
        self.eta, self.penalty = float(eta), float(penalty)
        self.line_search = bool(line_search)
        self.outer_iterations = int(outer_iterations)
        self.inner_iterations = max(1, int(iterations) // self.outer_iterations)
        self.workspace = _workspace(problem)
        self.multipliers = np.zeros((problem.horizon_steps, 2))

    def reset(self) -> None:
        self.multipliers[:] = 0.0

    def solve(self, problem: MPCProblem, data: PeriodData, plan: np.ndarray) -> SolveResult:
        ws, lagr = self.workspace, self.multipliers
        p = problem.prediction_horizon_steps
        lagr[:p] = 0.0
        cost, resid, it = K.solve_gd_al(
            data.w1, data.b1, data.w2, data.b2, data.y_hist, data.u_hist, data.u_fix,
            data.n_fix, data.edge, plan, data.target, p, data.lam, data.u_prev, data.u_lo,
            data.u_hi,
            self.outer_iterations, self.inner_iterations, self.eta, self.penalty,
            ARMIJO_MAX_BACKTRACKS if self.line_search else 0, ARMIJO_SUFFICIENT_DECREASE, lagr,
            ws.target_al, ws.weight_al, ws.grad, ws.trial, ws.x, ws.hid, ws.dlt, ws.gy, ws.ypred,
        )
        np.clip(lagr, -AL_MULTIPLIER_BOUND, AL_MULTIPLIER_BOUND, out=lagr)
        return SolveResult(cost, it, resid)


class MinMax:
    """Min-max (robust) NN-MPC: the worst case over the output biases ``b2 + corners_s``
    (S, 2), by projected subgradient descent."""

    def __init__(self, problem: MPCProblem, *, eta: float, iterations: int,
                 corners_s: np.ndarray):
        self.eta, self.iterations = float(eta), int(iterations)
        self.corners_s = np.array(corners_s, dtype=float)
        self._b2_set = np.zeros_like(self.corners_s)
        self.workspace = _workspace(problem)

    def reset(self) -> None:
        pass

    def solve(self, problem: MPCProblem, data: PeriodData, plan: np.ndarray) -> SolveResult:
        ws = self.workspace
        self._b2_set[:] = data.b2 + self.corners_s
        cost, it = K.solve_minmax_gd(
            data.w1, data.b1, data.w2, self._b2_set, data.y_hist, data.u_hist, data.u_fix,
            data.n_fix, data.edge, plan, data.target, data.weight, data.lam, data.u_prev, data.u_lo,
            data.u_hi, self.iterations, self.eta, ws.grad, ws.grad_best, ws.trial, ws.x, ws.hid,
            ws.dlt, ws.gy, ws.ypred,
        )
        return SolveResult(cost, it)
