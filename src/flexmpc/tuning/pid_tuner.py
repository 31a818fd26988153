"""Closed-loop tuning of the shipped PID class: every gain of both ends (proportional, integral,
derivative; for ``pid-2dof`` also the set-point weights and the feedforward's lag) optimised by
Nelder-Mead on a stated objective, from a SIMC start, with the same number of evaluations for
``pid``, ``pid-ff`` and ``pid-2dof``.

The objective (:class:`TuningObjective`) is the mean RMSE of the measured force over the two
ends, the references (step, ramp, sine, constant 12 N) and several twin seeds, each run after the
same unrecorded settling as the controller comparison.

Under a delay requirement (``required_margin_periods`` R, ``flexmpc tune-pid
--delay-margin-periods R``, 1 by default on the command line) the gains must also keep the loop
stable with ``1, ..., R`` periods more loop delay than the plant's, in the sense of
:mod:`flexmpc.tuning.delay_margin` (RMSE at most 2x the design delay's on every reference, every
step's error within max(10 % of the step, 0.1 N) from 1 s after it), on the objective's references
and seeds: the unconstrained optimum is checked; if it fails, a second Nelder-Mead, from the
unconstrained gains scaled down by :data:`DETUNE_FACTORS` in turn until they meet the requirement
(else from the SIMC start), minimises the objective plus a penalty on the violation, and the best
evaluated gains that meet the requirement are kept. A bound on the true contact force's step
overshoot (``max_overshoot_pct``, :data:`MAX_TRUE_OVERSHOOT_PCT` = 30 % on the command line)
joins the requirement the same way. Both tunings are reported. The tuned gains are written to a JSON
gains file (``flexmpc tune-pid --json gains.json``) that ``compare`` and ``reproduce`` read with
``--pid-gains``; the gains shipped as the defaults of ``pid`` and ``pid-ff``
(``flexmpc/data/pid_gains.json``) come from such a run, with the command recorded in the file.
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from scipy.optimize import minimize

from flexmpc import _io
from flexmpc._json import jsonable
from flexmpc.control.nnmpc import NNMPCConfig
from flexmpc.control.pid import PIDConfig, PIDController
from flexmpc.control.specs import PID_CONTROLLERS
from flexmpc.errors import InputError
from flexmpc.plant import PlantParams, small_signal_gain_N_per_V
from flexmpc.plant.params import plant_variant
from flexmpc.sim import make_reference, simulate_closed_loop
from flexmpc.sim.metrics import rmse_N, step_response_metrics
from flexmpc.tuning.delay_margin import (
    MarginCriteria,
    PlantFactory,
    ReferenceCheck,
    check_delay,
    loop_delay_periods,
)
from flexmpc.tuning.pid import simc_config, step_test

__all__ = ["TuningObjective", "PIDTuningResult", "static_gain_matrix", "plant_static_gain",
           "tune_pid_gains", "load_gains", "gains_configs", "gains_for_plant",
           "gains_for_loop_delay", "pid_configs_for_loop", "portable_command", "GAIN_FIELDS",
           "TUNED_CONTROLLERS", "SHIPPED_GAINS", "MAX_TRUE_OVERSHOOT_PCT"]

#: The PIDConfig fields a gains file sets (the rest, limits and period, come from the plant).
GAIN_FIELDS = ("kp_V_per_N", "ki_V_per_N_s", "kd_V_s_per_N", "derivative_filter_s",
               "tracking_time_s", "static_gain_N_per_V", "setpoint_weight", "preview_steps",
               "loop_delay_periods", "dominant_lag_s", "chain_filter_s")
#: Controllers a gains file can hold.
TUNED_CONTROLLERS = PID_CONTROLLERS
#: The bound on the true contact force's step overshoot the comparison tunes under, %
#: (``flexmpc tune-pid --max-overshoot-pct``).
MAX_TRUE_OVERSHOOT_PCT = 30.0
#: Score of a run whose true force cannot be judged (non-finite, out of the stroke), %.
_OVERSHOOT_PENALTY_PCT = 1e3
#: Score of a run that left the finite range or the stroke: a bad but finite number, so the
#: simplex moves away from it.
_PENALTY_N = 100.0
#: Added to the objective of gains that miss the delay requirement, N (about three times the
#: objective of the tuned gains), before the violation itself.
_MARGIN_PENALTY_N = 0.1
#: A step that never settled counts as settling this long after the criteria's time, s.
_UNSETTLED_S = 1.0
#: Scalings of the unconstrained gains tried, in turn, for a start that meets the delay
#: requirement.
DETUNE_FACTORS = (0.8, 0.65, 0.5, 0.4, 0.3)


@dataclass(frozen=True)
class TuningObjective:
    """What the tuner minimises.

    Attributes
    ----------
    references : tuple of str
        Reference names (:func:`flexmpc.sim.make_reference`).
    seeds : tuple of int
        Twin seeds (runout phases, noise); the score is the mean over all.
    settle_s : float
        Unrecorded closed-loop settling on the first reference value before each run, s.
    duration_s : float or None
        Record length of each run, s (None: each reference's own length).
    """

    references: tuple[str, ...] = ("step", "ramp", "sine", "constant")
    seeds: tuple[int, ...] = (0, 1, 2)
    settle_s: float = 1.0
    duration_s: float | None = 10.0

    def __post_init__(self) -> None:
        if not self.references or not self.seeds:
            raise InputError("the tuning objective needs at least one reference and one seed")
        if not (np.isfinite(self.settle_s) and self.settle_s >= 0):
            raise InputError(f"settle_s must be >= 0 s, got {self.settle_s!r}")
        if self.duration_s is not None and not (np.isfinite(self.duration_s)
                                                and self.duration_s > 0):
            raise InputError(f"duration_s must be a positive time in s, got {self.duration_s!r}")

    def describe(self) -> str:
        """One line stating the objective."""
        length = "each reference's length" if self.duration_s is None else f"{self.duration_s:g} s"
        return (f"mean RMSE of the measured force (both ends) over the references "
                f"{', '.join(self.references)} and twin seeds "
                f"{', '.join(map(str, self.seeds))}; {length} recorded after {self.settle_s:g} s "
                f"of unrecorded settling")


@dataclass(frozen=True)
class PIDTuningResult:
    """Outcome of :func:`tune_pid_gains` for one controller.

    Attributes
    ----------
    name : str
        One of :data:`TUNED_CONTROLLERS`.
    config : PIDConfig
        Tuned gains (limits and period of the plant).
    score_N : float
        Objective at the tuned gains, N.
    start_config : PIDConfig
        The SIMC start.
    start_score_N : float
    per_reference_N : dict
        Mean RMSE per reference at the tuned gains, N.
    evaluations : int
        Closed-loop objective evaluations used (both searches).
    required_margin_periods : int
        The delay requirement tuned under (0: none).
    margin_checks : dict
        ``{extra_delay_periods: {reference: ReferenceCheck}}`` of ``config`` at ``1, ..., R``
        (empty without a requirement).
    meets_requirement : bool or None
        ``config`` meets every requirement (the delay margin, the overshoot bound; None
        without one); False only if no gains evaluated met them, and then ``config`` is the
        unconstrained tuning.
    unconstrained : PIDTuningResult or None
        The tuning without the requirements, its checks filled in (None without one); the
        same gains as ``config`` where the requirements did not bind.
    tuned_under_requirement : bool
        ``config`` was chosen under the requirements (False: tuned without them, its checks
        only reported).
    overshoot_pct : float
        True contact force step overshoot at ``config``, %: per end the mean over the step
        runs' seeds of :func:`flexmpc.sim.metrics.step_response_metrics` of the true force
        (each run's mean over its steps), the worse end; nan where the objective has no step or
        the plant no true force.
    max_overshoot_pct : float or None
        The overshoot bound tuned under (None: none).
    """

    name: str
    config: PIDConfig
    score_N: float
    start_config: PIDConfig
    start_score_N: float
    per_reference_N: dict
    evaluations: int
    required_margin_periods: int = 0
    margin_checks: dict = field(default_factory=dict)
    meets_requirement: bool | None = None
    unconstrained: PIDTuningResult | None = None
    tuned_under_requirement: bool = False
    overshoot_pct: float = float("nan")
    max_overshoot_pct: float | None = None


def static_gain_matrix(plant: Any, *, du_V: float = 0.2, hold_s: float = 1.0,
                       seed: int = 0) -> np.ndarray:
    """Static gain matrix ``G[i, j]`` (force ``i`` per command ``j``, N/V) by open-loop steps,
    for a plant that is not the twin (on the twin the runout ripple biases it by 9-33 %:
    :func:`plant_static_gain` uses the twin's equilibria instead).

    From the plant's initial command, ``+du_V`` on command ``j`` held ``hold_s``; the change of
    the mean reading over the second half of the hold, per volt.

    Returns
    -------
    ndarray, shape (2, 2)
    """
    if not (np.isfinite(du_V) and du_V > 0):
        raise InputError(f"du_V must be a positive voltage, got {du_V!r}")
    dt = float(plant.control_period_s)
    n = max(4, int(round(hold_s / dt)))
    u0 = np.asarray(getattr(plant, "initial_command_V", np.mean(plant.input_limits_V, axis=1)),
                    dtype=float)
    g = np.zeros((2, 2))
    for j in range(2):
        plant.reset(seed=seed)
        base = np.mean([plant.step(u0) for _ in range(n)][n // 2:], axis=0)
        u = u0.copy()
        u[j] += du_V
        after = np.mean([plant.step(u) for _ in range(n)][n // 2:], axis=0)
        g[:, j] = (after - base) / du_V
    return g


def plant_static_gain(plant: Any) -> np.ndarray:
    """The feedforward's gain matrix for ``plant``, N/V, shape (2, 2): the twin's small-signal
    gain at its initial command (:func:`flexmpc.plant.small_signal_gain_N_per_V`) where the
    plant is the twin (has ``params``), else :func:`static_gain_matrix` by open-loop steps."""
    params = getattr(plant, "params", None)
    if isinstance(params, PlantParams):
        return small_signal_gain_N_per_V(params, u_V=np.asarray(plant.initial_command_V))
    return static_gain_matrix(plant, seed=0)


def _score(cfg: PIDConfig, make_plant: Callable[[int], Any], objective: TuningObjective
           ) -> tuple[float, dict, float]:
    """The objective, its value per reference, and the true-force step overshoot (the worse
    end of the mean over the step runs' seeds, %; nan without a step reference)."""
    per_ref: dict = {}
    overshoots: list[np.ndarray] = []
    for ref_name in objective.references:
        vals = []
        for seed in objective.seeds:
            plant = make_plant(seed)
            res = simulate_closed_loop(plant, PIDController(cfg), make_reference(ref_name),
                                       objective.duration_s, seed=seed,
                                       settle_s=objective.settle_s)
            faults = getattr(plant, "faults", ())
            ok = np.all(np.isfinite(res.y_N)) and "stroke_limit" not in faults
            vals.append(float(np.mean(rmse_N(res))) if ok else _PENALTY_N)
            if ref_name == "step":
                overshoots.append(step_response_metrics(res, true_force=True)[0] if ok
                                  else np.full(2, _OVERSHOOT_PENALTY_PCT))
        per_ref[ref_name] = float(np.mean(vals))
    overshoot = np.nan
    if overshoots and not np.all(np.isnan(overshoots)):
        overshoot = float(np.nanmax(np.nanmean(np.array(overshoots), axis=0)))
    return float(np.mean(list(per_ref.values()))), per_ref, overshoot


def _margin_checks(cfg: PIDConfig, make_delayed_plant: PlantFactory, objective: TuningObjective,
                   per_ref_N: dict, required: int, criteria: MarginCriteria
                   ) -> dict[int, dict[str, ReferenceCheck]]:
    """The delay checks of ``cfg`` at ``1, ..., required`` extra periods, stopping at the first
    that fails."""
    out: dict[int, dict[str, ReferenceCheck]] = {}
    for extra in range(1, required + 1):
        out[extra] = check_delay(lambda plant: PIDController(cfg), make_delayed_plant, extra,
                                 references=objective.references, seeds=objective.seeds,
                                 duration_s=objective.duration_s, settle_s=objective.settle_s,
                                 criteria=criteria, nominal_rmse_N=per_ref_N)
        if not all(c.passes for c in out[extra].values()):
            break
    return out


def _meets(checks: dict[int, dict[str, ReferenceCheck]], required: int) -> bool:
    return len(checks) == required and all(c.passes for refs in checks.values()
                                           for c in refs.values())


def _violation_N(checks: dict[int, dict[str, ReferenceCheck]], per_ref_N: dict,
                 criteria: MarginCriteria) -> float:
    """How far the checks miss the requirement: per reference the RMSE beyond the allowed
    ratio (N) plus the longest settling time beyond the allowed (s, read as N), 0 if met."""
    v = 0.0
    for refs in checks.values():
        for ref, c in refs.items():
            if not c.finite:
                v += _PENALTY_N
                continue
            v += max(0.0, c.rmse_mean_N - criteria.max_rmse_ratio * per_ref_N[ref])
            if c.worst_settling_time_s is not None:
                worst = c.worst_settling_time_s
                worst = criteria.settle_within_s + _UNSETTLED_S if np.isnan(worst) else worst
                v += max(0.0, worst - criteria.settle_within_s)
    return v


def _overshoot_violation_N(overshoot_pct: float, max_overshoot_pct: float | None) -> float:
    """The overshoot beyond the bound, 1 N per 100 % (0 if met or unbounded)."""
    if max_overshoot_pct is None:
        return 0.0
    if np.isnan(overshoot_pct):
        return _PENALTY_N
    return max(0.0, overshoot_pct - max_overshoot_pct) / 100.0


def _vector(cfg: PIDConfig, name: str) -> np.ndarray:
    """The searched parameters of ``cfg``: the six gains; for ``pid-2dof`` also the set-point
    weights and the feedforward's dominant lag (s)."""
    x = [*cfg.kp_V_per_N, *cfg.ki_V_per_N_s, *cfg.kd_V_s_per_N]
    if name == "pid-2dof":
        x += [*cfg.setpoint_weight, cfg.dominant_lag_s]
    return np.array(x)


def _with_gains(base: PIDConfig, x: np.ndarray) -> PIDConfig:
    g = np.abs(x)  # reflection keeps every gain >= 0 without a bound the simplex must respect
    cfg = replace(base, kp_V_per_N=(g[0], g[1]), ki_V_per_N_s=(g[2], g[3]),
                  kd_V_s_per_N=(g[4], g[5]))
    if g.size > 6:
        # the weights within [0, 1]; the lag within what the preview holds
        room_s = (base.preview_steps - base.loop_delay_periods) * base.control_period_s
        cfg = replace(cfg, setpoint_weight=(min(g[6], 1.0), min(g[7], 1.0)),
                      dominant_lag_s=float(min(g[8], room_s, 1.0)))
    return cfg


def _start_config(name: str, start: PIDConfig, gain: np.ndarray, *, preview_steps: int,
                  loop_delay: int, chain_filter_s: float) -> PIDConfig:
    """The SIMC start of controller ``name``: ``pid`` as it is; ``pid-ff`` with the measured
    static gain; ``pid-2dof`` with the preview, the loop delay, the chain inverse, set-point
    weights 1 and no lag."""
    if name == "pid":
        return start
    ff = replace(start, static_gain_N_per_V=tuple(map(tuple, gain.tolist())))
    if name == "pid-ff":
        return ff
    return replace(ff, preview_steps=preview_steps, loop_delay_periods=loop_delay,
                   chain_filter_s=chain_filter_s, setpoint_weight=(1.0, 1.0), dominant_lag_s=0.0)


def _initial_simplex(x0: np.ndarray) -> np.ndarray:
    steps = np.array([0.1, 0.1, 0.3 * x0[2] + 1.0, 0.3 * x0[3] + 1.0, 2e-3, 2e-3,
                      -0.2, -0.2, 5e-3][: x0.size])
    return np.vstack([x0, x0 + np.diag(steps)])


def tune_pid_gains(make_plant: Callable[[int], Any], *, objective: TuningObjective | None = None,
                   controllers: Sequence[str] = TUNED_CONTROLLERS, max_evaluations: int = 240,
                   tau_c_s: float = 0.01, base: PIDConfig | None = None,
                   on_evaluation: Callable[[str, int, float], None] | None = None,
                   required_margin_periods: int = 0,
                   make_delayed_plant: PlantFactory | None = None,
                   margin_controllers: Sequence[str] | None = None,
                   criteria: MarginCriteria | None = None,
                   max_overshoot_pct: float | None = None,
                   preview_steps: int | None = None,
                   chain_filter_s: float = 0.0,
                   ) -> dict[str, PIDTuningResult]:
    """Tune ``pid``, ``pid-ff`` and/or ``pid-2dof`` on the plant built by ``make_plant(seed)``.

    Start: the SIMC rules (:func:`flexmpc.tuning.pid.simc_config`, closed-loop time
    constant ``tau_c_s``) on the open-loop step model of seed 0, no derivative; ``pid-ff`` adds
    the reference feedforward through the inverse of :func:`plant_static_gain`; ``pid-2dof``
    reads ``preview_steps`` of the reference, leads by the plant's loop delay and inverts a
    sensor filter of ``chain_filter_s``. Then Nelder-Mead (scipy) over the six gains (for
    ``pid-2dof`` also the two set-point weights and the feedforward's dominant lag), at most
    ``max_evaluations`` objective evaluations for every controller alike.

    Parameters
    ----------
    make_plant : callable
        ``make_plant(seed) -> Plant``.
    objective : TuningObjective, optional
    controllers : sequence of str
        Any of :data:`TUNED_CONTROLLERS`.
    max_evaluations : int
    tau_c_s : float
        SIMC closed-loop time constant of the start, s.
    base : PIDConfig, optional
        Filter and tracking times kept (limits and period are the plant's).
    on_evaluation : callable, optional
        ``on_evaluation(controller, evaluation, score_N)`` after each evaluation (the score
        with the requirement's penalty during the constrained search).
    required_margin_periods : int
        Delay margin the gains must keep, periods (0: none; module docstring).
    make_delayed_plant : callable, optional
        ``make_delayed_plant(seed, extra_delay_periods) -> Plant``, the plant with that many
        more periods of loop delay (e.g. :func:`flexmpc.tuning.delay_margin.twin_factory`);
        required with a requirement; its ``design_loop_delay_periods`` (if any) is the loop
        delay ``pid-2dof`` leads by (else 1).
    margin_controllers : sequence of str, optional
        The controllers tuned under the requirements (default: all of ``controllers``); the
        others are tuned without them and their checks reported.
    criteria : MarginCriteria, optional
        What "stable" asks at an extra delay.
    max_overshoot_pct : float, optional
        Bound on the true contact force's step overshoot (:data:`MAX_TRUE_OVERSHOOT_PCT` in
        the comparison), % (None: none); needs ``step`` among the objective's references.
    preview_steps : int, optional
        Reference samples ``pid-2dof`` is given (default: the MPC's prediction horizon,
        :class:`~flexmpc.control.nnmpc.NNMPCConfig`).
    chain_filter_s : float
        Sensor filter time constant ``pid-2dof``'s feedforward inverts, s (0: none).

    Returns
    -------
    dict
        ``{controller: PIDTuningResult}``.
    """
    objective = objective or TuningObjective()
    bad = [c for c in controllers if c not in TUNED_CONTROLLERS]
    if bad or not controllers:
        raise InputError(f"controllers {list(controllers)!r}: allowed {', '.join(TUNED_CONTROLLERS)}",
                         param="controllers")
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, int) \
            or max_evaluations < 1:
        raise InputError(f"max_evaluations must be a positive integer, got {max_evaluations!r}")
    if isinstance(required_margin_periods, bool) or not isinstance(required_margin_periods, int) \
            or not 0 <= required_margin_periods <= 10:
        raise InputError(f"required_margin_periods must be an integer in 0..10, got "
                         f"{required_margin_periods!r}")
    if required_margin_periods and make_delayed_plant is None:
        raise InputError("a delay requirement needs make_delayed_plant(seed, extra_delay_periods)")
    if max_overshoot_pct is not None:
        if isinstance(max_overshoot_pct, bool) or not isinstance(max_overshoot_pct, (int, float)) \
                or not (0.0 < max_overshoot_pct < 1e3):
            raise InputError(f"max_overshoot_pct must be a percentage in (0, 1000), got "
                             f"{max_overshoot_pct!r}", param="max_overshoot_pct")
        if "step" not in objective.references:
            raise InputError("max_overshoot_pct needs the step reference among the objective's "
                             f"references, got {', '.join(objective.references)}",
                             param="max_overshoot_pct")
    preview = NNMPCConfig().prediction_horizon_steps if preview_steps is None else preview_steps
    constrained = set(controllers if margin_controllers is None else margin_controllers)
    criteria = criteria or MarginCriteria()
    plant0 = make_plant(0)
    lim = tuple(map(tuple, np.asarray(plant0.input_limits_V, dtype=float).tolist()))
    base = replace(base or PIDConfig(), input_limits_V=lim,
                   control_period_s=float(plant0.control_period_s), static_gain_N_per_V=None)
    start = simc_config(step_test(plant0, seed=0), tau_c_s, base)
    gain = plant_static_gain(make_plant(0))
    params = getattr(plant0, "params", None)
    loop_delay = (loop_delay_periods(params) if isinstance(params, PlantParams) else
                  int(getattr(make_delayed_plant, "design_loop_delay_periods", 1)))
    out: dict[str, PIDTuningResult] = {}
    for name in controllers:
        cfg0 = _start_config(name, start, gain, preview_steps=preview, loop_delay=loop_delay,
                             chain_filter_s=chain_filter_s)
        x0 = _vector(cfg0, name)
        simplex = _initial_simplex(x0)
        count = [0]
        cache: dict = {}

        def f(x, cfg0=cfg0, name=name, count=count, cache=cache):
            key = tuple(np.round(np.abs(x), 12))
            if key not in cache:
                cache[key] = _score(_with_gains(cfg0, x), make_plant, objective)[0]
                count[0] += 1
                if on_evaluation is not None:
                    on_evaluation(name, count[0], cache[key])
            return cache[key]

        start_score, start_per_ref, start_over = _score(cfg0, make_plant, objective)
        res = minimize(f, x0, method="Nelder-Mead",
                       options={"initial_simplex": simplex, "maxfev": max_evaluations,
                                "xatol": 1e-4, "fatol": 1e-5})
        best = _with_gains(cfg0, res.x)
        score, per_ref, over = _score(best, make_plant, objective)
        if start_score < score:  # never hand back worse than the start
            best, score, per_ref, over = cfg0, start_score, start_per_ref, start_over
        result = PIDTuningResult(name, best, score, cfg0, start_score, per_ref, count[0],
                                 overshoot_pct=over)
        if required_margin_periods or max_overshoot_pct is not None:
            result = _under_requirement(result, x0, simplex, make_plant, make_delayed_plant,
                                        objective, required_margin_periods, criteria,
                                        max_evaluations, name in constrained, on_evaluation,
                                        max_overshoot_pct)
        out[name] = result
    return out


def _under_requirement(free: PIDTuningResult, x0: np.ndarray, simplex: np.ndarray,
                       make_plant: Callable[[int], Any], make_delayed_plant: Any,
                       objective: TuningObjective, required: int, criteria: MarginCriteria,
                       max_evaluations: int, constrain: bool,
                       on_evaluation: Callable[[str, int, float], None] | None,
                       max_overshoot_pct: float | None = None,
                       ) -> PIDTuningResult:
    """The unconstrained tuning ``free`` checked against the requirements (the delay margin
    ``required``, the overshoot bound) and, where it fails and ``constrain``, the penalised
    search for gains that meet them."""
    def checks_of(cfg: PIDConfig, per_ref: dict) -> dict:
        if not required:
            return {}
        return _margin_checks(cfg, make_delayed_plant, objective, per_ref, required, criteria)

    def meets(chk: dict, overshoot: float) -> bool:
        return _meets(chk, required) and _overshoot_violation_N(overshoot,
                                                                max_overshoot_pct) == 0.0

    checks = checks_of(free.config, free.per_reference_N)
    ok = meets(checks, free.overshoot_pct)
    free = replace(free, required_margin_periods=required, margin_checks=checks,
                   meets_requirement=ok, max_overshoot_pct=max_overshoot_pct)
    if ok or not constrain:
        return replace(free, unconstrained=free, tuned_under_requirement=constrain)
    cfg0 = free.start_config
    count = [0]
    cache: dict = {}
    feasible: list[tuple[float, tuple]] = []  # (objective, key) of the gains that meet it

    def f(x: np.ndarray) -> float:
        key = tuple(np.round(np.abs(x), 12))
        if key not in cache:
            cfg = _with_gains(cfg0, x)
            score, per_ref, over = _score(cfg, make_plant, objective)
            # the margin's runs only where the overshoot's bound is met (they cost as much
            # again)
            over_v = _overshoot_violation_N(over, max_overshoot_pct)
            chk = checks_of(cfg, per_ref) if over_v == 0.0 else {}
            if over_v == 0.0 and _meets(chk, required):
                cache[key] = score
                feasible.append((score, key))
            else:
                cache[key] = (score + _MARGIN_PENALTY_N + over_v
                              + _violation_N(chk, per_ref, criteria))
            count[0] += 1
            if on_evaluation is not None:
                on_evaluation(free.name, free.evaluations + count[0], cache[key])
        return cache[key]

    # a start that meets the requirements: the unconstrained parameters detuned (all scaled
    # down together) until they do, else the SIMC start
    x_free = _vector(free.config, free.name)
    start, start_simplex = x0, simplex
    for factor in DETUNE_FACTORS:
        f(factor * x_free)
        if feasible:
            start = factor * x_free
            start_simplex = np.vstack([start, start + np.diag(0.1 * np.abs(start) + 1e-4)])
            break
    minimize(f, start, method="Nelder-Mead",
             options={"initial_simplex": start_simplex, "maxfev": max_evaluations,
                      "xatol": 1e-4, "fatol": 1e-5})
    evaluations = free.evaluations + count[0]
    if not feasible:
        return replace(free, evaluations=evaluations, unconstrained=free,
                       tuned_under_requirement=True)
    key = min(feasible)[1]
    best = _with_gains(cfg0, np.asarray(key))
    score, per_ref, over = _score(best, make_plant, objective)
    chk = checks_of(best, per_ref)
    return replace(free, config=best, score_N=score, per_reference_N=per_ref,
                   evaluations=evaluations, margin_checks=chk, overshoot_pct=over,
                   meets_requirement=meets(chk, over), unconstrained=free,
                   tuned_under_requirement=True)


def _config_gains(cfg: PIDConfig) -> dict:
    d = asdict(cfg)
    return {k: (None if d[k] is None else
                [list(v) if isinstance(v, tuple) else v for v in d[k]]
                if isinstance(d[k], tuple) else d[k]) for k in GAIN_FIELDS}


def _margin_entry(r: PIDTuningResult) -> dict:
    return jsonable({
        "required_margin_periods": r.required_margin_periods,
        "max_overshoot_pct": r.max_overshoot_pct,
        "true_force_overshoot_pct": r.overshoot_pct,
        "meets_requirement": r.meets_requirement,
        "extra_delay": {
            f"+{e}": {ref: {"rmse_mean_N": c.rmse_mean_N, "rmse_ratio": c.rmse_ratio,
                            "worst_settling_time_s": c.worst_settling_time_s,
                            "passes": c.passes}
                      for ref, c in refs.items()}
            for e, refs in r.margin_checks.items()
        },
    })


def _controller_entry(r: PIDTuningResult) -> dict:
    entry = {
        "gains": _config_gains(r.config),
        "score_N": r.score_N,
        "per_reference_N": r.per_reference_N,
        "start_gains": _config_gains(r.start_config),
        "start_score_N": r.start_score_N,
        "evaluations": r.evaluations,
        "true_force_overshoot_pct": jsonable(r.overshoot_pct),
    }
    if r.required_margin_periods or r.max_overshoot_pct is not None:
        entry["tuned_under_requirement"] = r.tuned_under_requirement
        entry["delay_margin"] = _margin_entry(r)
        u = r.unconstrained
        if u is not None:
            entry["unconstrained"] = {"gains": _config_gains(u.config), "score_N": u.score_N,
                                      "per_reference_N": u.per_reference_N,
                                      "evaluations": u.evaluations,
                                      "delay_margin": _margin_entry(u)}
    return entry


def portable_command(command: str) -> str:
    """``command`` with every argument that is a path reduced to its file name.

    A gains file records the command that tuned it, and reports quote that command; the folder
    it was written to on the tuning machine (a temporary or home directory) is no part of what
    reproduces it.

    Examples
    --------
    >>> portable_command("flexmpc tune-pid --json /tmp/bl/gains.json --plant calibrated")
    'flexmpc tune-pid --json gains.json --plant calibrated'
    """
    try:
        parts = shlex.split(command)
    except ValueError:  # unbalanced quotes: leave the words as they are
        parts = command.split()
    out = []
    for part in parts:
        flag, eq, value = part.partition("=") if part.startswith("-") else ("", "", part)
        if not eq:
            flag, value = "", part
        if "/" in value and "://" not in value:  # a path, not an address
            value = PurePosixPath(value).name or value
        out.append(flag + eq + value)
    return " ".join(shlex.quote(p) for p in out)


def gains_document(results: dict[str, PIDTuningResult], objective: TuningObjective, *,
                   plant: str, command: str, elapsed_s: float | None = None,
                   criteria: MarginCriteria | None = None) -> dict:
    """The JSON document of a tuning run (what ``flexmpc tune-pid --json`` writes): per
    controller the gains, their scores and, under a delay requirement, their checks and the
    unconstrained tuning beside them."""
    doc = {
        "kind": "flexmpc-pid-gains",
        "version": 1,
        "command": portable_command(command),
        "plant": plant,
        "objective": {**asdict(objective), "statement": objective.describe()},
        "elapsed_s": elapsed_s,
        "controllers": {name: _controller_entry(r) for name, r in results.items()},
    }
    bounds = {r.max_overshoot_pct for r in results.values()} - {None}
    if bounds:
        doc["overshoot_requirement"] = {
            "max_overshoot_pct": max(bounds),
            "tuned_under_it": [n for n, r in results.items()
                               if r.tuned_under_requirement and r.max_overshoot_pct is not None],
            "statement": "the true contact force's overshoot beyond the new set point on the "
                         "step reference (per step over the step size, mean over the steps and "
                         "the seeds, the worse end) at most the bound",
        }
    if any(r.required_margin_periods for r in results.values()):
        criteria = criteria or MarginCriteria()
        doc["delay_requirement"] = {
            "required_margin_periods": max(r.required_margin_periods for r in results.values()),
            "tuned_under_it": [n for n, r in results.items() if r.tuned_under_requirement],
            "criteria": {**asdict(criteria), "statement": criteria.describe()},
        }
    return doc


#: The shipped gains files, per plant variant (``--pid-gains fast`` / ``--pid-gains calibrated``).
SHIPPED_GAINS = {
    "fast": Path(__file__).resolve().parent.parent / "data" / "pid_gains.json",
    "calibrated": Path(__file__).resolve().parent.parent / "data" / "pid_gains_calibrated.json",
}


def gains_for_plant(plant: str | Path | None) -> str | None:
    """The shipped gains that fit ``--plant`` when no ``--pid-gains`` is given: the variant's
    own for a variant name with shipped gains other than the registry's (``calibrated``), else
    ``None`` (the registry's defaults, tuned on the fast twin)."""
    name = None if plant is None else str(plant)
    return name if name in SHIPPED_GAINS and name != "fast" else None


def gains_for_loop_delay(loop_delay_periods: int | None) -> str | None:
    """The shipped gains tuned for a loop of ``loop_delay_periods`` when they are not the
    registry's: the variant of :data:`SHIPPED_GAINS` whose twin has that loop delay
    (``calibrated`` for 2), ``None`` where the registry's gains (tuned on the fast twin, loop
    delay 1) fit or the delay is unknown.  A PID tuned for a shorter loop rings on a longer
    one (``docs/control.md``, "Delay margin"), so ``run`` and its fallback pick their gains by
    the loop they control."""
    if loop_delay_periods is None:
        return None
    if plant_variant("fast").loop_delay_periods == loop_delay_periods:
        return None
    for variant in SHIPPED_GAINS:
        if plant_variant(variant).loop_delay_periods == loop_delay_periods:
            return variant
    return None


def pid_configs_for_loop(loop_delay_periods: int | None) -> dict[str, dict]:
    """``{controller: gains}`` of :func:`gains_for_loop_delay` (``{}``: the registry's)."""
    variant = gains_for_loop_delay(loop_delay_periods)
    return {} if variant is None else gains_configs(load_gains(variant))


def load_gains(path: str | Path) -> dict:
    """Read and check a gains file (or the shipped one of a plant variant named ``fast`` or
    ``calibrated``, :data:`SHIPPED_GAINS`); returns the document.  The file is a regular file
    of at most :data:`flexmpc._io.MAX_JSON_BYTES`.

    Raises
    ------
    InputError
        If the file is missing, not JSON, not a gains file, or holds gains PIDConfig refuses.
    """
    path = SHIPPED_GAINS.get(str(path), Path(path))
    text = _io.read_text_bounded(path, max_bytes=_io.MAX_JSON_BYTES, what="--pid-gains",
                                kind="JSON")
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise InputError(f"--pid-gains {str(path)!r} is not a readable JSON file: {exc}") from None
    if not isinstance(doc, dict) or doc.get("kind") != "flexmpc-pid-gains" \
            or not isinstance(doc.get("controllers"), dict):
        raise InputError(f"--pid-gains {str(path)!r} is not a gains file of flexmpc tune-pid")
    for name, entry in doc["controllers"].items():
        if name not in TUNED_CONTROLLERS or not isinstance(entry, dict) \
                or not isinstance(entry.get("gains"), dict):
            raise InputError(f"--pid-gains {str(path)!r}: entry {name!r} is not one of "
                             f"{', '.join(TUNED_CONTROLLERS)} with a 'gains' table")
        PIDConfig.from_mapping(entry["gains"])  # refuses bad gains with a message
    return doc


def gains_configs(doc: dict) -> dict[str, dict]:
    """``{controller: {PIDConfig field: value}}`` of a gains document (``compare`` configs)."""
    return {name: dict(entry["gains"]) for name, entry in doc["controllers"].items()}

