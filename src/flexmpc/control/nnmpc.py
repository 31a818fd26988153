"""NN-based MPC (Section II-B) and its variants: adaptive output bias (Algorithm 1), terminal
constraint (14), full online update, min-max robust MPC, Gauss-Newton solver."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flexmpc import _limits
from flexmpc._validate import check_int, check_limit_pairs, check_number, replace_from_mapping
from flexmpc.control import kernels as K
from flexmpc.control.estimator import DisturbanceEstimator
from flexmpc.control.kernel_period import (
    CODE_BAD_MEASUREMENT,
    CODE_EXTRAPOLATING,
    CODE_NONFINITE,
    CODE_OK,
    CODE_SATURATED,
    gn_period,
)
from flexmpc.control.problem import (
    LINE_SEARCH_START_FACTOR,
    OVERSHOOT_BAND_N,
    OVERSHOOT_FLOOR_N,
    OVERSHOOT_SHARE,
    SETTLE_STEPS,
    SETTLED_OUTPUT_BOUND,
    SINGULAR_GAIN_DETERMINANT,
    STATIC_GAIN_STEP,
    MPCProblem,
    PeriodData,
    ProblemSnapshot,
    terminal_constraint_horizon,
)
from flexmpc.control.protocol import (
    STATUS_EXTRAPOLATING,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_SATURATED,
    ControllerInfo,
)
from flexmpc.control.solvers import (
    AugmentedLagrangian,
    GaussNewton,
    GradientDescent,
    MinMax,
    Solver,
)
from flexmpc.errors import InputError
from flexmpc.narx import NarxWeights, check_sample_period

__all__ = [
    "NNMPCConfig",
    "NNMPC",
    "NNMPCSnapshot",
    "gd_step_size",
    "static_input_gain",
    "terminal_constraint_horizon",
    "DEFAULT_INPUT_LIMITS_V",
    "SENSOR_FILTER_UNKNOWN",
    "sensor_filter_of",
]

#: The amplifier's safe command range per channel (inner, outer), V: the twin's defaults.
DEFAULT_INPUT_LIMITS_V = _limits.DEFAULT_INPUT_LIMITS_V

SOLVERS = ("gd", "gn")
#: A command within this of its limit (scaled units) counts as at the limit; a feature beyond
#: the identification box [-1, 1] by more than this counts as extrapolating.
LIMIT_TOLERANCE = 1e-9
#: The status of each code :func:`~flexmpc.control.kernel_period.gn_period` returns.
_STATUS_OF_CODE = {CODE_OK: STATUS_OK, CODE_SATURATED: STATUS_SATURATED,
                   CODE_EXTRAPOLATING: STATUS_EXTRAPOLATING, CODE_NONFINITE: STATUS_NONFINITE}
DISTURBANCE_MODELS = ("output", "input")
#: ``sensor_filter_s`` of a machine whose load-cell filter is not known: the true-force terms
#: are off (``ControllerInfo.extra["true_force"]`` says so).
SENSOR_FILTER_UNKNOWN = "unknown"
#: The sources of a model file's ``sensor_filter_s`` that the controller takes as known.
_KNOWN_FILTER_SOURCES = ("option", "twin")


#: Largest iterations x P x M (x terminal outer iterations) of one step: ten times the largest
#: point of the paper's Table VI grid (N = 100, P = 20, M = 10), so a step's time is bounded.
MAX_STEP_WORK = 200_000


@dataclass(frozen=True)
class NNMPCConfig:
    """Settings of :class:`NNMPC` (all variants); validated at construction.

    Attributes
    ----------
    prediction_horizon_steps : int
        ``P`` (paper: 7).
    control_horizon_steps : int
        ``M``, inputs held after it (paper: 2).
    move_weight : float
        ``lambda`` of cost (4), scaled units (paper: 0.1).
    solver : {"gd", "gn"}
        Gradient descent (5)-(6), or projected Levenberg-Marquardt on the sum of squares.
    iterations : int
        ``N``: gradient-descent iterations (or LM iterations) per period.
    line_search : bool
        With the gradient-descent solver (also inside the terminal constraint's augmented
        Lagrangian; not robust): backtrack each
        step from ``eta`` by halving until the cost falls by Armijo's rule
        (:func:`flexmpc.control.kernels.solve_gd_armijo`); with the automatic ``eta`` the first
        trial is ``LINE_SEARCH_START_FACTOR`` times it; ``False``: the fixed step of (6).
    learning_rate : float or None
        ``eta``; ``None`` picks ``0.9 / L`` with ``L`` the largest curvature of the cost over the
        model's operating box (:func:`gd_step_size`), so the step suits each model.
    tolerance : float
        Stop when no scaled input moves more than this in an iteration (0: always ``N``).
    warm_start : bool
        Start from the previous plan shifted by one period instead of Algorithm 1 lines 1-3
        (every ``u`` equal to the last command).
    bias_gain : float
        Gain ``g`` of the update from the one-step prediction error ``e`` (scaled units; 0: a
        static model).  With ``disturbance_model = "output"`` it is Algorithm 1 line 12,
        ``b2 <- b2 + g e`` (the paper has ``g = 1``); a gain ``g < 1`` is the steady-state Kalman
        filter of a random-walk bias.
    disturbance_model : {"output", "input"}
        Where the estimated disturbance enters the network: ``"output"``, the output-layer bias
        ``b2`` (paper); ``"input"``, an offset ``d`` added to every command the network sees
        (past and planned), updated by ``d <- d + g G^-1 e`` with ``G`` the network's static
        input gain at the centre of its box.  An input offset keeps the network's features on
        the manifold it was trained on; ``docs/control.md`` shows why that matters.
    model_input_margin : float or None
        With ``disturbance_model = "input"``: use the network as it is within its scaled
        identification box widened by this margin, ``[-1 - m, 1 + m]`` in every feature, and
        beyond it its first-order extension at the boundary (value and gradient continuous,
        the boundary's slope kept), so that the commands reach ``input_limits_V`` wherever the
        set point needs them; ``None``: the network as it is everywhere.
    delay_steps : {0, 1}
        Timing: 0 (ours): ``u(k)`` computed from ``y(k)`` is applied over ``[k, k+1)``;
        1 (paper-literal Algorithm 1): it is applied one period later, over ``[k+1, k+2)``.
    terminal : bool
        Enforce the terminal constraint (14) over ``N_c`` steps by an augmented Lagrangian.
    terminal_penalty : float
        Penalty ``rho`` of the augmented Lagrangian.
    terminal_outer_iterations : int
        Multiplier updates per period (``iterations`` is split among them).
    robust_bias_N : float
        Half-width of the output-bias uncertainty box, N (> 0: min-max robust MPC).
    online_rate : float
        Step of the per-sample gradient update of every weight (> 0: full online update).
    input_limits_V : tuple of (low, high) per channel
        Command limits, V.
    late_weight : float
        With the Gauss-Newton solver: weight of the *late* scenario in the cost, the tracking
        rows predicted with every input one period later than the model's delay (0: the plain
        cost (4)).  The plan then also suits a loop one period slower than designed: the delay
        margin (``docs/control.md``).
    sensor_filter_s : float, "unknown" or None
        The load cell's first-order filter time constant, s, behind which the contact force
        lies: ``None`` takes it from the model file where its source is ``"option"`` or
        ``"twin"`` (:func:`sensor_filter_of`), else it is unknown; ``"unknown"``: not known.
        Unknown, the true-force terms are off and ``ControllerInfo.extra["true_force"]`` says
        so.
    true_force_weight : float
        With the Gauss-Newton solver: ``w_f``, weight of the true force's tracking rows
        ``sqrt(w_f) (r - f)`` in cost (4), ``f`` the force behind the sensor predicted from
        the rollout (:func:`~flexmpc.control.kernels.true_force`; 0: none).
    overshoot_weight : float
        With the Gauss-Newton solver: ``rho``, weight of the soft bound on the true force's
        overshoot beyond the target in the step's direction (0: none).
    overshoot_share : float
        The overshoot the bound allows, as a share of the step still to go
        ``|r(k+1+j) - y(k)|``.
    overshoot_band_N : float
        The bound is active only where the step still to go exceeds this, N.
    overshoot_floor_N : float
        The least overshoot the bound allows, N.
    """

    prediction_horizon_steps: int = 7
    control_horizon_steps: int = 2
    move_weight: float = 0.1
    solver: str = "gd"
    iterations: int = 100
    line_search: bool = False
    learning_rate: float | None = None
    tolerance: float = 0.0
    warm_start: bool = False
    bias_gain: float = 0.0
    disturbance_model: str = "output"
    model_input_margin: float | None = None
    delay_steps: int = 0
    terminal: bool = False
    terminal_penalty: float = 10.0
    terminal_outer_iterations: int = 4
    robust_bias_N: float = 0.0
    online_rate: float = 0.0
    input_limits_V: tuple = field(default=DEFAULT_INPUT_LIMITS_V)
    late_weight: float = 0.0
    sensor_filter_s: float | str | None = None
    true_force_weight: float = 0.0
    overshoot_weight: float = 0.0
    overshoot_share: float = OVERSHOOT_SHARE
    overshoot_band_N: float = OVERSHOOT_BAND_N
    overshoot_floor_N: float = OVERSHOOT_FLOOR_N

    def __post_init__(self) -> None:
        def _int(name: str, lo: int, hi: int) -> None:
            check_int(name, getattr(self, name), lo, hi)

        def _float(name: str, lo: float, hi: float) -> None:
            check_number(name, getattr(self, name), lo, hi)

        _int("prediction_horizon_steps", 1, 100)
        _int("control_horizon_steps", 1, 100)
        if self.control_horizon_steps > self.prediction_horizon_steps:
            raise InputError(
                f"control_horizon_steps ({self.control_horizon_steps}) must not exceed "
                f"prediction_horizon_steps ({self.prediction_horizon_steps})"
            )
        _float("move_weight", 0.0, 1e6)
        if self.solver not in SOLVERS:
            raise InputError(f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        _int("iterations", 1, 100_000)
        if not isinstance(self.line_search, (bool, np.bool_)):
            raise InputError(f"line_search must be true or false, got {self.line_search!r}")
        if self.learning_rate is not None:
            _float("learning_rate", 1e-12, 1e3)
            if self.learning_rate <= 0:
                raise InputError(f"learning_rate must be positive, got {self.learning_rate}")
        _float("tolerance", 0.0, 1.0)
        _float("bias_gain", 0.0, 2.0)
        if self.disturbance_model not in DISTURBANCE_MODELS:
            raise InputError(
                f"disturbance_model must be one of {', '.join(DISTURBANCE_MODELS)}, got "
                f"{self.disturbance_model!r}"
            )
        _int("delay_steps", 0, 1)
        if self.model_input_margin is not None:
            _float("model_input_margin", 0.0, 100.0)
        _float("terminal_penalty", 1e-6, 1e6)
        if self.terminal_penalty <= 0:
            raise InputError("terminal_penalty must be positive")
        _int("terminal_outer_iterations", 1, 1000)
        work = (self.iterations * self.prediction_horizon_steps * self.control_horizon_steps
                * (self.terminal_outer_iterations if self.terminal else 1))
        if work > MAX_STEP_WORK:
            raise InputError(
                f"iterations x prediction_horizon_steps x control_horizon_steps"
                f"{' x terminal_outer_iterations' if self.terminal else ''} = {work} exceeds "
                f"{MAX_STEP_WORK}: one step could take far longer than a control period"
            )
        _float("robust_bias_N", 0.0, 100.0)
        _float("online_rate", 0.0, 10.0)
        object.__setattr__(self, "input_limits_V",
                           check_limit_pairs("input_limits_V", self.input_limits_V))
        if self.terminal and self.robust_bias_N > 0:
            raise InputError("terminal and robust_bias_N > 0 cannot be combined")
        if self.solver == "gn" and (self.terminal or self.robust_bias_N > 0):
            raise InputError("solver 'gn' is for the plain cost; use 'gd' with terminal or robust")
        _float("late_weight", 0.0, 100.0)
        if self.late_weight > 0 and self.solver != "gn":
            raise InputError(f"late_weight = {self.late_weight} needs solver 'gn', got "
                             f"{self.solver!r}")
        if self.sensor_filter_s is not None and self.sensor_filter_s != SENSOR_FILTER_UNKNOWN:
            if isinstance(self.sensor_filter_s, str):
                raise InputError(
                    f"sensor_filter_s must be a time constant in s, {SENSOR_FILTER_UNKNOWN!r} "
                    f"or None (from the model file), got {self.sensor_filter_s!r}",
                    param="sensor_filter_s")
            _float("sensor_filter_s", 0.0, _limits.MAX_SENSOR_FILTER_S)
        _float("true_force_weight", 0.0, 1e3)
        _float("overshoot_weight", 0.0, 1e6)
        _float("overshoot_share", 0.0, 1.0)
        _float("overshoot_band_N", 0.0, 100.0)
        _float("overshoot_floor_N", 0.0, 100.0)
        for name in ("true_force_weight", "overshoot_weight"):
            if getattr(self, name) > 0 and self.solver != "gn":
                raise InputError(f"{name} = {getattr(self, name)} needs solver 'gn', got "
                                 f"{self.solver!r}", param=name)

    @classmethod
    def from_mapping(cls, values: dict[str, Any], base: NNMPCConfig | None = None) -> NNMPCConfig:
        """Config from a mapping (a TOML ``[controller]`` table); unknown keys are refused."""
        return replace_from_mapping(cls, values, base, what="controller")


def sensor_filter_of(model: Any, config: NNMPCConfig) -> tuple[float | None, str]:
    """The load cell's filter time constant the controller uses, s, and where it comes from.

    ``config.sensor_filter_s`` where it is a number (``"config"``); ``"unknown"`` there, or
    ``None`` with a model file that does not state it, gives ``(None, "unknown")``; else the
    model file's ``sensor_filter_s`` where its ``sensor_filter_source`` is ``"option"`` or
    ``"twin"`` (that source).
    """
    value = config.sensor_filter_s
    if value == SENSOR_FILTER_UNKNOWN:
        return None, SENSOR_FILTER_UNKNOWN
    if value is not None:
        return float(value), "config"
    meta = getattr(model, "metadata_", None)
    if isinstance(meta, dict) and meta.get("sensor_filter_source") in _KNOWN_FILTER_SOURCES:
        tau = meta.get("sensor_filter_s")
        if isinstance(tau, (int, float)) and 0.0 <= float(tau) <= _limits.MAX_SENSOR_FILTER_S:
            return float(tau), str(meta["sensor_filter_source"])
    return None, SENSOR_FILTER_UNKNOWN


def _filter_factor(tau_s: float | None, period_s: float | None, config: NNMPCConfig
                   ) -> float | None:
    """``exp(-T / tau)`` of the sensor filter (0 without a filter), or ``None`` where it is
    unknown or the true-force terms are off."""
    if tau_s is None or not (config.true_force_weight > 0 or config.overshoot_weight > 0):
        return None
    if period_s is None:
        raise InputError("true_force_weight and overshoot_weight need the control period: the "
                         "model records none; give control_period_s", param="control_period_s")
    return math.exp(-period_s / tau_s) if tau_s > 0 else 0.0


def problem_from_config(weights: NarxWeights, config: NNMPCConfig,
                        sensor_filter_factor: float | None = None) -> MPCProblem:
    """The :class:`~flexmpc.control.problem.MPCProblem` of ``config`` on ``weights``, with the
    sensor filter's ``exp(-T / tau)`` (``None``: unknown, the true-force terms off)."""
    c, w = config, weights
    p, m = c.prediction_horizon_steps, c.control_horizon_steps
    n_c = terminal_constraint_horizon(w.n_y, w.n_u, m, p) if c.terminal else 0
    edge = (1.0 + c.model_input_margin
            if c.model_input_margin is not None and c.disturbance_model == "input" else None)
    return MPCProblem(weights=w, prediction_horizon_steps=p, control_horizon_steps=m,
                      move_weight=c.move_weight, input_limits_V=c.input_limits_V,
                      delay_steps=c.delay_steps, terminal_steps=n_c, model_box_edge=edge,
                      late_weight=c.late_weight, sensor_filter_factor=sensor_filter_factor,
                      true_force_weight=c.true_force_weight, overshoot_weight=c.overshoot_weight,
                      overshoot_share=c.overshoot_share, overshoot_band_N=c.overshoot_band_N,
                      overshoot_floor_N=c.overshoot_floor_N)


def gd_step_size(weights: NarxWeights, config: NNMPCConfig, *, n_points: int = 24,
                 seed: int = 0) -> float:
    """A gradient-descent rate for this model: ``0.9 / L``.

    ``L`` is the largest eigenvalue of the Gauss-Newton Hessian ``2 (J'W J + lambda D'D)`` of the
    cost, taken over the model's own steady states: ``n_points`` constant commands drawn in the
    scaled box [-1, 1] (plus its centre), each run through the network for
    :data:`~flexmpc.control.problem.SETTLE_STEPS` periods (states beyond
    :data:`~flexmpc.control.problem.SETTLED_OUTPUT_BOUND` are skipped).  Below ``2 / L``
    gradient descent on a quadratic model of the cost cannot diverge; checking the curvature of
    each model is what keeps one fixed ``eta`` from diverging on another model.
    """
    problem = problem_from_config(weights, config)
    p, m = problem.prediction_horizon_steps, problem.control_horizon_steps
    horizon = problem.horizon_steps
    ws = K.Workspace(weights.hidden, weights.n_y, weights.n_u, horizon, m)
    rng = np.random.default_rng(seed)
    d_mat = np.eye(2 * m) - np.eye(2 * m, k=-2)
    w_rows = np.ones(horizon)
    if config.terminal:
        w_rows[p:] = 0.5 * config.terminal_penalty / (1.0 + config.terminal_penalty)
    big = 0.0
    commands = np.vstack([np.zeros((1, 2)), rng.uniform(-1.0, 1.0, (n_points, 2))])
    for u_s in commands:
        feat_y = settled_history(weights, u_s)
        if not np.all(np.isfinite(feat_y)) or np.max(np.abs(feat_y)) > SETTLED_OUTPUT_BOUND:
            continue
        u_hist = np.tile(u_s, (weights.n_u, 1))
        U = np.tile(u_s, (m, 1))
        u_fix = u_hist[:1].copy()
        K.jacobian(weights.w1, weights.b1, weights.w2, weights.b2, feat_y, u_hist, u_fix,
                   config.delay_steps, problem.edge, U, ws.x, ws.hid, ws.dlt, ws.ypred, ws.sens,
                   ws.dx, ws.a)
        s = (ws.sens * np.sqrt(w_rows)[:, None, None]).reshape(2 * horizon, 2 * m)
        hess = 2.0 * (s.T @ s + config.move_weight * d_mat.T @ d_mat)
        big = max(big, float(np.linalg.eigvalsh(hess)[-1]))
    if big <= 0.0:
        raise InputError("the model has no finite steady state in its box; set learning_rate")
    return 0.9 / big


def settled_history(weights: NarxWeights, u_s: np.ndarray, n: int = SETTLE_STEPS) -> np.ndarray:
    """The network's own output history after holding ``u_s`` (scaled) ``n`` steps."""
    feat_y = np.zeros((weights.n_y, 2))
    for _ in range(n):
        x = np.concatenate([feat_y.ravel(), np.tile(u_s, weights.n_u)])
        y = weights.predict_scaled(x)
        feat_y[1:] = feat_y[:-1].copy()
        feat_y[0] = y
    return feat_y


def static_input_gain(weights: NarxWeights, u_s: np.ndarray | None = None) -> np.ndarray:
    """The network's steady-state gain ``d y_s / d u_s`` (2, 2) at command ``u_s`` (scaled,
    default the centre of the box), by central differences (step
    :data:`~flexmpc.control.problem.STATIC_GAIN_STEP`) of its settled output."""
    u0 = np.zeros(2) if u_s is None else np.asarray(u_s, dtype=float)
    g = np.zeros((2, 2))
    h = STATIC_GAIN_STEP
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        up, um = settled_history(weights, u0 + e)[0], settled_history(weights, u0 - e)[0]
        g[:, j] = (up - um) / (2 * h)
    return g


@dataclass(frozen=True)
class NNMPCSnapshot:
    """Everything fixed about an :class:`NNMPC`, public (what the C export renders).

    Attributes
    ----------
    name : str
    config : NNMPCConfig
    problem : MPCProblem
        The network, its scaling, horizons, move weight, limits and delay.
    eta : float
        The gradient-descent rate in use.
    u_lo_s, u_hi_s : ndarray, shape (2,)
        The command limits, scaled.
    gain_inv : ndarray, shape (2, 2)
        ``G^-1`` of the input-offset update (identity with the output bias).
    offset_to_bias : ndarray, shape (2, 2)
        ``G``, the static input gain, that carries the part of an input-offset correction
        beyond the model's box into the output bias (identity with the output bias).
    """

    name: str
    config: NNMPCConfig
    problem: MPCProblem
    eta: float
    u_lo_s: np.ndarray
    u_hi_s: np.ndarray
    gain_inv: np.ndarray
    offset_to_bias: np.ndarray

    @property
    def weights(self) -> NarxWeights:
        """The identified network."""
        return self.problem.weights


def _make_solver(problem: MPCProblem, c: NNMPCConfig, eta: float, weights: NarxWeights
                 ) -> Solver:
    if c.terminal:
        return AugmentedLagrangian(problem, eta=eta, iterations=c.iterations,
                                   outer_iterations=c.terminal_outer_iterations,
                                   penalty=c.terminal_penalty, line_search=c.line_search)
    if c.robust_bias_N > 0:
        corners = np.array([[0.0, 0.0], [1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)
        return MinMax(problem, eta=eta, iterations=c.iterations,
                      corners_s=corners * (c.robust_bias_N * weights.y_gain))
    if c.solver == "gn":
        return GaussNewton(problem, iterations=c.iterations, tolerance=c.tolerance)
    return GradientDescent(problem, eta=eta, iterations=c.iterations, tolerance=c.tolerance,
                           line_search=c.line_search)


class NNMPC:
    """NN-based MPC of the two end forces, with the variants of the paper and beyond.

    Composed of an :class:`~flexmpc.control.problem.MPCProblem` (what is optimised), a
    :class:`~flexmpc.control.solvers.Solver` (GD, GN, augmented Lagrangian or min-max) and a
    :class:`~flexmpc.control.estimator.DisturbanceEstimator` (bias, input offset, online
    update).

    Parameters
    ----------
    model : NarxNet or NarxWeights
        The identified network (its weights are copied; the adaptive and online variants change
        only the copy).
    config : NNMPCConfig, optional
    name : str
        Reported in results.
    control_period_s : float, optional
        The loop's period, s; refused when the model records another sample period.

    Notes
    -----
    Timing (``docs/control.md``): ``step(y(k), r(k+1..k+P))`` returns ``u(k)``, applied over
    ``[k, k+1)``, so the model's prediction of ``y(k+1)`` already depends on the decision.  With
    ``delay_steps = 1`` (paper-literal) the returned command is the one decided one period
    earlier and the decision starts at ``u(k+1)``.
    """

    def __init__(self, model: Any, config: NNMPCConfig | None = None, *, name: str = "nnmpc",
                 control_period_s: float | None = None):
        self.weights = NarxWeights.from_model(model)
        self.config = config or NNMPCConfig()
        self.name = name
        c, w = self.config, self.weights
        check_sample_period(w.sample_period_s, control_period_s)
        #: the load cell's filter time constant in use, s (``None``: unknown), and its source
        self.sensor_filter_s, self.sensor_filter_source = sensor_filter_of(model, c)
        period = w.sample_period_s if w.sample_period_s is not None else control_period_s
        self.problem = problem_from_config(
            w, c, _filter_factor(self.sensor_filter_s, period, c))
        # what the status says of the true-force terms where they were asked for but are off
        self._true_force_note = (
            "off: the sensor filter is unknown"
            if (c.true_force_weight > 0 or c.overshoot_weight > 0)
            and self.sensor_filter_s is None else None)
        self.preview_steps = self.problem.horizon_steps
        if c.learning_rate is not None:
            self.eta = c.learning_rate
        else:
            # the line search starts above the worst-case stable step and halves down to it
            start = LINE_SEARCH_START_FACTOR if c.line_search else 1.0
            self.eta = start * gd_step_size(w, c)
        self.solver = _make_solver(self.problem, c, self.eta, w)
        gain_inv = offset_to_bias = np.eye(2)
        if c.disturbance_model == "input" and c.bias_gain > 0:
            g = static_input_gain(w)
            if not np.all(np.isfinite(g)) or abs(np.linalg.det(g)) < SINGULAR_GAIN_DETERMINANT:
                raise InputError("the model's static input gain is singular; use "
                                 "disturbance_model = 'output'")
            gain_inv, offset_to_bias = np.linalg.inv(g), g
        self.estimator = DisturbanceEstimator(
            w, bias_gain=c.bias_gain, input_model=c.disturbance_model == "input",
            gain_inv=gain_inv, offset_to_bias=offset_to_bias, online_rate=c.online_rate,
            offset_bound_s=self.problem.u_hi_s - self.problem.u_lo_s)
        m = c.control_horizon_steps
        self._ws = self.solver.workspace
        self._U = np.zeros((m, 2))
        # the command-side rows in one array, so that adding the input-disturbance estimate to
        # all of them is one operation: u(k-1), ..., u(k-n_u), u(k-1-n_u) (the late scenario's
        # oldest); the fixed u (delay); the last command; the command box (low, high); views
        # of it below
        n_u = w.n_u
        self._u_all = np.zeros(PeriodData.u_rows_shape(n_u))
        self._u_hist = self._u_all[:n_u]
        self._u_hist_ext = self._u_all[:n_u + 1]
        self._u_fix = self._u_all[n_u + 1:n_u + 2]
        self._u_prev = self._u_all[n_u + 2]
        self._u_all[n_u + 3], self._u_all[n_u + 4] = self.problem.u_lo_s, self.problem.u_hi_s
        # the same rows as the network sees them (plus the input-disturbance estimate): what the
        # solver reads, with the network in use and the histories
        self._eff_all = np.zeros_like(self._u_all)
        self._data = PeriodData(self.problem, self.estimator.network, self._eff_all)
        self._y_hist = self._data.y_hist
        self._target = self._data.target
        self._up_eff = self._data.u_prev
        self._lo_s, self._hi_s = self.problem.u_lo_s, self.problem.u_hi_s
        self._at_limit = np.zeros(2)
        self._pred_s = np.zeros(2)
        self._d_last = np.zeros(2)
        # constants of every step, computed once: the scaling and the variant's branches
        self._y_min, self._y_gain = np.array(w.y_min_N, dtype=float), np.array(w.y_gain)
        self._u_min, self._u_gain = np.array(w.u_min_V, dtype=float), np.array(w.u_gain)
        self._y_gain_min = float(np.min(self._y_gain))
        self._input_model = self.estimator.input_model
        self._late = self.problem.late_weight > 0.0
        self._p_rows = self.preview_steps
        # the command and the prediction, unscaled together: rows (u_s, y_s), gains, offsets
        self._out_s = np.zeros((2, 2))
        self._out_gain = np.vstack([self._u_gain, self._y_gain])
        self._out_min = np.vstack([self._u_min, self._y_min])
        #: one compiled call per period (:meth:`_step_fused`) where the solver is Gauss-Newton;
        #: ``False`` runs the numpy body (:meth:`_step_python`) instead
        self._fused = isinstance(self.solver, GaussNewton)
        self._out_N = np.zeros((3, 2))
        self._gn_args = self._fused_args() if self._fused else ()
        self.last_info = ControllerInfo()
        #: set True to keep each period's optimisation problem in :attr:`last_problem`
        self.record_problems = False
        #: the last period's problem (a :class:`~flexmpc.control.problem.ProblemSnapshot`),
        #: kept while :attr:`record_problems` is set
        self.last_problem: ProblemSnapshot | None = None
        self.reset(np.zeros((w.n_y, 2)) + w.unscale_y(np.zeros(2)),
                   np.zeros((w.n_u, 2)) + w.unscale_u(np.zeros(2)))

    def _fused_args(self) -> tuple:
        """The arguments of :func:`~flexmpc.control.kernel_period.gn_period` after
        ``have_pred``: the arrays are this controller's own (filled in place), so they are
        bound once."""
        est, ws, data, sol = self.estimator, self._ws, self._data, self.solver
        return (
            self._y_min, self._y_gain, est.w1, est.b1, est.w2, est.b2, est.weights.b2,
            est.offset_s, est.gain_inv, est.offset_to_bias, est.bias_to_offset,
            est.offset_bound_s, est.bias_gain, est.input_model, est.online_rate, est.x_last,
            est.hidden_buffer, self._pred_s, self._at_limit, self._d_last, self._y_hist,
            self._target, data.weight, self._u_all, self._eff_all, data.u_fix_late,
            data.late_weight, data.lam, data.edge, data.n_fix, bool(self.config.warm_start),
            self._U, sol.iterations, sol.initial_damping, sol.tolerance, ws.x, ws.hid, ws.dlt,
            ws.ypred, ws.sens, ws.dx, ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step, ws.trial,
            ws.x_late, ws.hid_late, ws.dlt_late, ws.ypred_late, ws.sens_late, self._lo_s,
            self._hi_s, LIMIT_TOLERANCE, self._out_gain, self._out_min, self._out_N,
            *data.true_force_args(), ws.force, ws.os_sign, ws.os_eps, ws.dforce,
        )

    # ------------------------------------------------------------------------------- state
    @property
    def sample_period_s(self) -> float | None:
        """The model's sample period, s (``None``: not recorded)."""
        return self.weights.sample_period_s

    def snapshot(self) -> NNMPCSnapshot:
        """The controller's fixed part, public (see :class:`NNMPCSnapshot`)."""
        return NNMPCSnapshot(
            name=self.name, config=self.config, problem=self.problem, eta=float(self.eta),
            u_lo_s=self.problem.u_lo_s, u_hi_s=self.problem.u_hi_s,
            gain_inv=self.estimator.gain_inv.copy(),
            offset_to_bias=self.estimator.offset_to_bias.copy(),
        )

    @property
    def plan_V(self) -> np.ndarray:
        """The last plan ``u(k+n_fix), ..., u(k+n_fix+M-1)`` (M, 2), V."""
        return self.weights.unscale_u(self._U - self.estimator.offset_s)

    @property
    def output_bias(self) -> np.ndarray:
        """The output-layer bias ``b2`` in use (scaled units), shape (2,)."""
        return self.estimator.b2.copy()

    @property
    def current_weights(self) -> NarxWeights:
        """The network as it is now (changed by the online update, and ``b2`` by the bias)."""
        e = self.estimator
        return replace(self.weights, w1=e.w1.copy(), b1=e.b1.copy(), w2=e.w2.copy(),
                       b2=e.b2.copy())

    def reset(self, y_past: np.ndarray, u_past: np.ndarray) -> None:
        """Restart from past measurements (h, 2) N and commands (h, 2) V, oldest first.

        Restores the identified weights (the bias and any online changes are forgotten) and
        starts bumplessly from the last command.
        """
        w = self.weights
        y = _rows(y_past, "y_past", w.n_y)
        u = _rows(u_past, "u_past", w.n_u)
        self.estimator.reset()
        self.solver.reset()
        ys, us = w.scale_y(y), w.scale_u(u)
        self._y_hist[:] = ys[::-1][: w.n_y]
        # u_hist holds u(k-1), u(k-2), ... relative to the next step (and one more, the late
        # scenario's oldest: the oldest given, repeated where there is none)
        self._u_hist[:] = us[::-1][: w.n_u]
        given = np.asarray(u_past, dtype=float)
        self._u_hist_ext[w.n_u] = w.scale_u(given[-w.n_u - 1] if given.shape[0] > w.n_u
                                            else u[0])
        self._u_fix[0] = us[-1]
        self._u_prev[:] = us[-1]
        self._U[:] = us[-1]
        self._have_pred = False
        self._at_limit[:] = 0.0
        self._d_last[:] = 0.0
        self.last_info = ControllerInfo(output_bias=self.estimator.b2.copy())

    # -------------------------------------------------------------------------------- step
    def step(self, y_measured: np.ndarray, reference_future: np.ndarray) -> np.ndarray:
        """One period: measurement ``y(k)`` (2,) N and preview (preview_steps, 2) N to ``u`` V."""
        t0 = time.perf_counter()
        y = np.asarray(y_measured, dtype=float)
        r = np.asarray(reference_future, dtype=float)
        p_rows = self._p_rows
        if y.shape != (2,):
            self._bad_measurement(y_measured)
        if r.ndim != 2 or r.shape[1] != 2 or r.shape[0] < p_rows:
            self._bad_reference(r)
        if self._fused and not self.record_problems:
            return self._step_fused(y, r, t0)
        if not (math.isfinite(y[0]) and math.isfinite(y[1])):
            self._bad_measurement(y_measured)
        if not np.isfinite(r[:p_rows]).all():
            self._bad_reference(r)
        return self._step_python(y, r, t0)

    @staticmethod
    def _bad_measurement(y_measured: Any) -> None:
        raise InputError(
            f"y_measured must be two finite forces (inner, outer) in N, got {y_measured!r}"
        )

    def _bad_reference(self, r: np.ndarray) -> None:
        raise InputError(
            f"reference_future must be {self._p_rows} finite rows of (inner, outer) N, "
            f"got shape {r.shape}"
        )

    def _step_fused(self, y: np.ndarray, r: np.ndarray, t0: float) -> np.ndarray:
        """:meth:`step` for the Gauss-Newton solver in one compiled call
        (:func:`~flexmpc.control.kernel_period.gn_period`; equal to :meth:`_step_python`)."""
        out = self._out_N
        cost, iters, code, extrapolating = gn_period(y, r, self._have_pred, *self._gn_args)
        if code < 0:
            self._bad_measurement(y) if code == CODE_BAD_MEASUREMENT else self._bad_reference(r)
        self._have_pred = True
        extra = {}
        if extrapolating:
            extra["extrapolating"] = True
        if self._input_model:
            extra["input_disturbance_V"] = out[2].tolist()
        if self._true_force_note is not None:
            extra["true_force"] = self._true_force_note
        u_V = out[0].copy()
        self.last_info = ControllerInfo._make((
            cost, iters, out[1].copy(), self.estimator.b2.copy(), time.perf_counter() - t0,
            _STATUS_OF_CODE[code], extra))
        return u_V

    def _step_python(self, y: np.ndarray, r: np.ndarray, t0: float) -> np.ndarray:
        """:meth:`step`'s body in numpy, for every solver (and the plain twin of
        :meth:`_step_fused`)."""
        p_rows = self._p_rows
        c = self.config
        est = self.estimator
        ys = (y - self._y_min) * self._y_gain - 1.0
        # Algorithm 1 lines 10-12: prediction error of y(k) into the estimate
        if self._have_pred:
            est.update(ys, self._pred_s, self._at_limit, self._u_hist[0])
        # shift the output history: y_hist[0] = y(k)
        yh = self._y_hist
        for i in range(yh.shape[0] - 1, 0, -1):
            yh[i] = yh[i - 1]
        yh[0] = ys
        target = self._target
        np.subtract(r[:p_rows], self._y_min, out=target)
        np.multiply(target, self._y_gain, out=target)
        np.subtract(target, 1.0, out=target)
        # the inputs as the network sees them (plus the input-disturbance estimate)
        d = est.offset_s
        np.add(self._u_all, d, out=self._eff_all)
        if self._late:
            self._data.fill_late()
        # initial plan: Algorithm 1 lines 1-3, or the previous plan shifted
        if c.warm_start and self._have_pred:
            self._U[:-1] = self._U[1:].copy()
            self._U += d - self._d_last
        else:
            self._U[:] = self._up_eff
        self._d_last[:] = d
        n_fix = c.delay_steps
        if self.record_problems:
            self.last_problem = self._data.snapshot(self._U)
        cost, iters, resid = self.solver.solve(self.problem, self._data, self._U)
        ws = self._ws
        status = STATUS_OK
        # U.sum() is nan exactly when some entry is nan or of mixed infinities, inf when one is
        if not (math.isfinite(cost) and math.isfinite(self._U.sum())):
            status = STATUS_NONFINITE
            self._U[:] = self._up_eff
            ws.ypred[0] = self._y_hist[0]
        # the command applied over [k, k+1) and the one-step prediction of y(k+1)
        u_apply = self._u_fix[0].copy() if n_fix == 1 else self._U[0] - d
        at = self._at_limit
        extrapolating = K.step_flags(u_apply, self._lo_s, self._hi_s, ws.x[0], LIMIT_TOLERANCE,
                                     at)
        if status == STATUS_OK:
            if at[0] or at[1]:
                status = STATUS_SATURATED
            elif extrapolating:
                status = STATUS_EXTRAPOLATING
        self._pred_s[:] = ws.ypred[0]
        est.record(ws.x[0])
        self._have_pred = True
        uh = self._u_hist_ext
        for i in range(uh.shape[0] - 1, 0, -1):
            uh[i] = uh[i - 1]
        uh[0] = u_apply
        if n_fix == 1:
            self._u_fix[0] = self._U[0] - d
            self._u_prev[:] = self._U[0] - d
        else:
            self._u_prev[:] = u_apply
        extra = {}
        if extrapolating:
            extra["extrapolating"] = True
        if self._input_model:
            # the whole estimate as an equivalent input offset: the offset, and what the
            # output bias carries (beyond the model's box) back through the static gain
            e, g = est.b2 - est.weights.b2, est.bias_to_offset
            d_total = d + (g[:, 0] * e[0] + g[:, 1] * e[1])
            extra["input_disturbance_V"] = (d_total / self._u_gain).tolist()
        if c.terminal:
            extra["terminal_residual_N"] = float(resid / self._y_gain_min)
        if self._true_force_note is not None:
            extra["true_force"] = self._true_force_note
        out = self._out_s
        out[0] = u_apply
        out[1] = self._pred_s
        out = (out + 1.0) / self._out_gain + self._out_min  # a new array every step
        u_V = out[0]
        self.last_info = ControllerInfo(
            cost=float(cost), iterations=int(iters), prediction_N=out[1],
            output_bias=est.b2.copy(), solve_time_s=time.perf_counter() - t0, status=status,
            extra=extra,
        )
        return u_V


def _rows(arr: np.ndarray, name: str, need: int) -> np.ndarray:
    a = np.asarray(arr, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < need or not np.all(np.isfinite(a)):
        raise InputError(
            f"{name} must be at least {need} finite rows of (inner, outer), got shape {a.shape}"
        )
    return a[-need:]
