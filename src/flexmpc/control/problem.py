"""The NN-MPC optimisation problem: its fixed specification, each period's data, and a snapshot.

:class:`MPCProblem` is what does not change from period to period (the network and its scaling,
how the network is used beyond its box, the horizons, the move weight, the limits and the
delay); :class:`PeriodData` holds the arrays a solver reads each period (preallocated, filled in
place by :class:`~flexmpc.control.nnmpc.NNMPC`); :class:`ProblemSnapshot` is a frozen copy of
one period's problem with the plan it started from (what ``flexmpc bench`` times, and what the
tests replay).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexmpc.narx import NarxWeights

__all__ = [
    "GN_INITIAL_DAMPING",
    "AL_MULTIPLIER_BOUND",
    "ARMIJO_SUFFICIENT_DECREASE",
    "ARMIJO_MAX_BACKTRACKS",
    "LINE_SEARCH_START_FACTOR",
    "SETTLE_STEPS",
    "SETTLED_OUTPUT_BOUND",
    "STATIC_GAIN_STEP",
    "SINGULAR_GAIN_DETERMINANT",
    "OVERSHOOT_SHARE",
    "OVERSHOOT_BAND_N",
    "OVERSHOOT_FLOOR_N",
    "MPCProblem",
    "PeriodData",
    "ProblemSnapshot",
    "terminal_constraint_horizon",
]

#: Initial Levenberg-Marquardt damping ``mu`` of the Gauss-Newton solver, relative to the
#: diagonal of ``J'J`` (scaled units); it shrinks by 0.3 on each accepted step.
GN_INITIAL_DAMPING = 1e-3
#: Bound on each augmented-Lagrangian multiplier between periods (scaled units): a multiplier
#: that keeps growing means an infeasible terminal constraint, not a useful warm start.
AL_MULTIPLIER_BOUND = 1e3
#: Periods the network is run under a constant command to reach its steady state (its static
#: map); the paper's networks settle within about 20.
SETTLE_STEPS = 200
#: Largest |scaled output| of a settled state that the step-size estimate keeps; beyond it the
#: network has left its range (a scaled output of 3 is twice the identified span away).
SETTLED_OUTPUT_BOUND = 3.0
#: Sufficient-decrease factor ``sigma`` of the gradient-descent line search (Armijo): a trial is
#: taken when the cost falls by at least ``sigma g'(U - trial)``.
ARMIJO_SUFFICIENT_DECREASE = 1e-4
#: Halvings of the step the line search tries before it stops (2^-20 of ``eta`` at the last).
ARMIJO_MAX_BACKTRACKS = 20
#: With the line search and the automatic step, each step is first tried at this many times
#: ``0.9 / L`` (:func:`~flexmpc.control.nnmpc.gd_step_size`): ``L`` is the largest curvature over
#: the model's whole box, far above the curvature where the controller runs on a model of the
#: whole working space, and the halvings keep every accepted step a descent.  Measured on the
#: working-space model (step reference, nominal and mismatched twin): ``adaptive-gd`` 0.122 N
#: RMSE at 1x, 0.035 N at 8x and 32x, the Gauss-Newton optimum 0.034 N.
LINE_SEARCH_START_FACTOR = 32.0
#: Central-difference step of the static input gain, scaled units.
STATIC_GAIN_STEP = 1e-3
#: Below this |det G| the static input gain counts as singular.
SINGULAR_GAIN_DETERMINANT = 1e-6
#: The true force's overshoot bound allows this share of the step still to go,
#: ``|r(k+1+j) - y(k)|``, beyond the target (``docs/control.md``).
OVERSHOOT_SHARE = 0.1
#: The bound is active only where the step still to go exceeds this, N: about three times the
#: calibrated twin's load-cell noise (0.03 N rms), so noise and ripple never set a direction.
OVERSHOOT_BAND_N = 0.1
#: The least overshoot the bound allows, N: the runout ripple's size on the calibrated twin.
OVERSHOOT_FLOOR_N = 0.05


def terminal_constraint_horizon(n_y: int, n_u: int, m: int, p: int) -> int:
    """``N_c = max(n_y + 1, n_u + 1 + M - P)`` of Proposition 2."""
    return max(n_y + 1, n_u + 1 + m - p)


@dataclass(frozen=True)
class MPCProblem:
    """What the NN-MPC optimises, fixed for a controller's life.

    Attributes
    ----------
    weights : NarxWeights
        The identified network, its scaling and sample period.
    prediction_horizon_steps : int
        ``P``.
    control_horizon_steps : int
        ``M``: inputs held after it.
    move_weight : float
        ``lambda`` of cost (4), scaled units.
    input_limits_V : tuple of (low, high) per channel
        Command limits, V.
    delay_steps : {0, 1}
        Periods between the decision and its application.
    terminal_steps : int
        ``N_c`` rows of the terminal constraint (14) after the ``P`` tracked rows (0: none).
    late_weight : float
        Weight of the *late* scenario in the cost (0: none): the same tracking rows predicted
        with every input one period later than designed, so that the plan also suits a loop
        one period slower (:func:`~flexmpc.control.kernels.solve_gn_two_delays`).
    model_box_edge : float or None
        How the network is used beyond its identification box [-1, 1] (scaled): ``None``, as it
        is everywhere; ``e``, as it is within ``[-e, e]`` in every feature and, beyond, its
        first-order Taylor extension at the nearest point of that box (value and gradient
        continuous, the boundary's slope kept: :func:`flexmpc.narx.rollout`).
    sensor_filter_factor : float or None
        ``a = exp(-T / tau)`` of the load cell's first-order filter (time constant ``tau``,
        period ``T``), in [0, 1); ``None``: the filter is unknown and the true-force terms are
        off (:func:`~flexmpc.control.kernels.solve_gn_true_force`).
    true_force_weight : float
        ``w_f``: weight of the true force's tracking rows (0: none).
    overshoot_weight : float
        ``rho``: weight of the true force's soft overshoot bound (0: none).
    overshoot_share : float
        The overshoot the bound allows, as a share of the step still to go.
    overshoot_band_N, overshoot_floor_N : float
        The bound is active only where the step still to go exceeds ``overshoot_band_N``; it
        allows at least ``overshoot_floor_N``, N.
    """

    weights: NarxWeights
    prediction_horizon_steps: int
    control_horizon_steps: int
    move_weight: float
    input_limits_V: tuple
    delay_steps: int = 0
    terminal_steps: int = 0
    model_box_edge: float | None = None
    late_weight: float = 0.0
    sensor_filter_factor: float | None = None
    true_force_weight: float = 0.0
    overshoot_weight: float = 0.0
    overshoot_share: float = OVERSHOOT_SHARE
    overshoot_band_N: float = OVERSHOOT_BAND_N
    overshoot_floor_N: float = OVERSHOOT_FLOOR_N

    @property
    def true_force_on(self) -> bool:
        """Whether the cost has true-force terms: a known sensor filter and a positive
        ``true_force_weight`` or ``overshoot_weight``."""
        return self.sensor_filter_factor is not None and (
            self.true_force_weight > 0.0 or self.overshoot_weight > 0.0)

    def true_force_args(self) -> tuple:
        """``(a_f, w_f, rho, share, band_s, floor_s)`` of
        :func:`~flexmpc.control.kernels.solve_gn_true_force` (scaled units; ``w_f = rho = 0``
        where the terms are off)."""
        gain = np.asarray(self.weights.y_gain, dtype=float)
        on = self.true_force_on
        return (float(self.sensor_filter_factor) if on else 0.0,
                float(self.true_force_weight) if on else 0.0,
                float(self.overshoot_weight) if on else 0.0, float(self.overshoot_share),
                self.overshoot_band_N * gain, self.overshoot_floor_N * gain)

    @property
    def horizon_steps(self) -> int:
        """Rows of the prediction: ``P + N_c``."""
        return self.prediction_horizon_steps + self.terminal_steps

    @property
    def edge(self) -> float:
        """``model_box_edge`` as the kernels take it (``inf``: no extension)."""
        return float("inf") if self.model_box_edge is None else float(self.model_box_edge)

    @property
    def u_lo_s(self) -> np.ndarray:
        """Lower command limits, scaled, shape (2,)."""
        return self.weights.scale_u(np.asarray(self.input_limits_V, dtype=float)[:, 0])

    @property
    def u_hi_s(self) -> np.ndarray:
        """Upper command limits, scaled, shape (2,)."""
        return self.weights.scale_u(np.asarray(self.input_limits_V, dtype=float)[:, 1])


class PeriodData:
    """One period's problem data as the solvers read it (preallocated; filled in place).

    Attributes
    ----------
    w1, b1, w2, b2 : ndarray
        The network in use (the estimator's arrays: the bias and online update change them).
    y_hist : ndarray, shape (n_y, 2)
        ``y(k), y(k-1), ...``, scaled.
    u_hist : ndarray, shape (n_u, 2)
        ``u(k-1), u(k-2), ...`` as the network sees them, scaled.
    u_fix : ndarray, shape (1, 2)
        The input already decided (``delay_steps = 1``).
    n_fix : int
        ``delay_steps``.
    u_hist_late, u_fix_late : ndarray, shapes (n_u, 2), (2, 2)
        The late scenario's inputs: ``u(k-2), ..., u(k-1-n_u)``; ``u(k-1)`` then ``u_fix``
        (:meth:`fill_late` fills ``u_fix_late``).
    n_fix_late : int
        ``delay_steps + 1``.
    late_weight : float
        ``late_weight`` of the problem.
    edge : float
        Where the network's first-order extension starts (scaled; ``inf``: nowhere).
    target, weight : ndarray, shape (H, 2)
        Tracked references (scaled) and row weights of cost (4).
    lam : float
        ``move_weight``.
    u_prev : ndarray, shape (2,)
        The input before the plan, as the network sees it.
    u_lo, u_hi : ndarray, shape (2,)
        The command box as the network sees it.
    tf_a, tf_weight, os_weight, os_share : float
        The true-force terms (:meth:`MPCProblem.true_force_args`; weights 0: off).
    os_band_s, os_floor_s : ndarray, shape (2,)
        The overshoot bound's band and floor, scaled.
    """

    @staticmethod
    def u_rows_shape(n_u: int) -> tuple[int, int]:
        """Shape of the command-side array for ``n_u`` input lags; its rows are
        ``u(k-1), ..., u(k-n_u)``, ``u(k-1-n_u)``, the fixed input, the input before the plan,
        the box's low and high."""
        return (n_u + 5, 2)

    def __init__(self, problem: MPCProblem, network: tuple, u_rows: np.ndarray):
        w = problem.weights
        self.w1, self.b1, self.w2, self.b2 = network
        self.y_hist = np.zeros((w.n_y, 2))
        n_u = w.n_u
        if u_rows.shape != self.u_rows_shape(n_u):
            raise ValueError(f"u_rows must have shape {self.u_rows_shape(n_u)}, "
                             f"got {u_rows.shape}")
        self.u_hist = u_rows[:n_u]
        self.u_hist_late = u_rows[1:n_u + 1]
        self.u_fix = u_rows[n_u + 1:n_u + 2]
        self.u_prev = u_rows[n_u + 2]
        self.u_lo, self.u_hi = u_rows[n_u + 3], u_rows[n_u + 4]
        self.n_fix = int(problem.delay_steps)
        self.n_fix_late = self.n_fix + 1
        self.u_fix_late = np.zeros((2, 2))
        self.late_weight = float(problem.late_weight)
        self.edge = problem.edge
        self.target = np.zeros((problem.horizon_steps, 2))
        self.weight = np.ones((problem.horizon_steps, 2))
        self.lam = float(problem.move_weight)
        (self.tf_a, self.tf_weight, self.os_weight, self.os_share, self.os_band_s,
         self.os_floor_s) = problem.true_force_args()

    def true_force_args(self) -> tuple:
        """``(a_f, w_f, rho, share, band_s, floor_s)``: the true-force arguments of
        :func:`~flexmpc.control.kernels.solve_gn_true_force` (its buffers follow them)."""
        return (self.tf_a, self.tf_weight, self.os_weight, self.os_share, self.os_band_s,
                self.os_floor_s)

    def fill_late(self) -> None:
        """Fill the late scenario's :attr:`u_fix_late` from this period's rows: ``u(k-1)``,
        then the fixed input."""
        self.u_fix_late[0] = self.u_hist[0]
        self.u_fix_late[1] = self.u_fix[0]

    def snapshot(self, plan: np.ndarray) -> ProblemSnapshot:
        """A frozen copy of this period's problem, starting from ``plan`` (M, 2)."""
        return ProblemSnapshot(
            w1=self.w1.copy(), b1=self.b1.copy(), w2=self.w2.copy(), b2=self.b2.copy(),
            y_hist=self.y_hist.copy(), u_hist=self.u_hist.copy(), u_fix=self.u_fix.copy(),
            n_fix=self.n_fix, edge=self.edge, U0=plan.copy(), target=self.target.copy(),
            weight=self.weight.copy(), lam=self.lam, u_prev=self.u_prev.copy(),
            u_lo=self.u_lo.copy(), u_hi=self.u_hi.copy(), late_weight=self.late_weight,
            u_hist_late=self.u_hist_late.copy(), u_fix_late=self.u_fix_late.copy(),
            true_force=tuple(np.copy(v) if isinstance(v, np.ndarray) else v
                             for v in self.true_force_args()),
        )


@dataclass(frozen=True)
class ProblemSnapshot:
    """One period's optimisation problem, frozen (see :class:`PeriodData` for the fields);
    ``U0`` (M, 2) is the plan the solver started from."""

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    y_hist: np.ndarray
    u_hist: np.ndarray
    u_fix: np.ndarray
    n_fix: int
    edge: float
    U0: np.ndarray
    target: np.ndarray
    weight: np.ndarray
    lam: float
    u_prev: np.ndarray
    u_lo: np.ndarray
    u_hi: np.ndarray
    late_weight: float = 0.0
    u_hist_late: np.ndarray | None = None
    u_fix_late: np.ndarray | None = None
    true_force: tuple | None = None

    def late_args(self) -> tuple:
        """``(u_hist_late, u_fix_late, n_fix + 1, late_weight)``: the late scenario's arguments
        of :func:`~flexmpc.control.kernels.solve_gn_two_delays` (its buffers follow them)."""
        u_hist = self.u_hist if self.u_hist_late is None else self.u_hist_late
        u_fix = np.vstack([self.u_fix, self.u_fix]) if self.u_fix_late is None \
            else self.u_fix_late
        return (u_hist, u_fix, self.n_fix + 1, float(self.late_weight))

    def true_force_args(self) -> tuple:
        """``(a_f, w_f, rho, share, band_s, floor_s)`` of
        :func:`~flexmpc.control.kernels.solve_gn_true_force` (off where not recorded)."""
        if self.true_force is None:
            return (0.0, 0.0, 0.0, OVERSHOOT_SHARE, np.zeros(2), np.zeros(2))
        return self.true_force

    def model_args(self) -> tuple:
        """``(w1, b1, w2, b2, y_hist, u_hist, u_fix, n_fix, edge)``: the kernels' leading
        arguments."""
        return (self.w1, self.b1, self.w2, self.b2, self.y_hist, self.u_hist, self.u_fix,
                self.n_fix, self.edge)

    def cost_args(self) -> tuple:
        """``(target, weight, lam, u_prev, u_lo, u_hi)``: the arguments after the plan."""
        return (self.target, self.weight, self.lam, self.u_prev, self.u_lo, self.u_hi)

    @property
    def sizes(self) -> tuple[int, int, int, int, int]:
        """``(hidden, n_y, n_u, H, M)``, the sizes of a :class:`~flexmpc.control.kernels.Workspace`."""
        return (self.w1.shape[0], self.y_hist.shape[0], self.u_hist.shape[0],
                self.target.shape[0], self.U0.shape[0])
