"""The delay margin of a controller on a plant: how many periods of loop delay beyond the one
it was designed for it stands.

**Loop delay** ``d``: the first reading that shows command ``k`` is reading ``k + d``. On the
twin ``d = command_delay_periods + 1`` (the fast twin 1, the calibrated twin 2); one period more
is one more period of the twin's own I/O delay line (``PlantParams.command_delay_periods``).

**Stable at an extra delay** ``e`` (the criteria of :class:`MarginCriteria`, defaults in
brackets): with ``e`` periods added to the plant's delay, on every reference (step, ramp, sine,
constant) and every seed, every reading is finite and the flexures stay within their stroke;
the RMSE of the measured force (mean of the two ends, :func:`flexmpc.sim.metrics.rmse_N`, mean
over the seeds) is at most ``max_rmse_ratio`` [2] times the same at the design delay; and on
every seed every step of the reference, at both ends, settles into the band
``max(10 % of the step, 0.1 N)`` within ``settle_within_s`` [1 s] and stays there to the next
step (:func:`flexmpc.sim.metrics.settles_within`: the error's 50 ms trailing mean, so that one
noisy reading is not a loop leaving its band; vacuous for a reference without a step).

**Delay margin**: the largest ``E <= max_extra_periods`` with the loop stable at every extra
delay ``1, ..., E`` (0 if it is not at ``+1``), provided the loop passes at its design delay
(finite, within the stroke, every step settled as above; else the margin is 0 and
``design_passes`` false: a limit cycle is no reference for the ratio); ``capped`` says that
every delay searched passed, so the margin is at least ``E``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from flexmpc._json import jsonable
from flexmpc.control.registry import make_controller
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.sim import make_reference, simulate_closed_loop
from flexmpc.sim.metrics import (
    SETTLE_BAND_FRACTION,
    SETTLE_BAND_MIN_N,
    SETTLE_FILTER_S,
    rmse_N,
    step_settling,
)
from flexmpc.sim.references import REFERENCE_NAMES

__all__ = [
    "MAX_EXTRA_PERIODS",
    "MarginCriteria",
    "ReferenceCheck",
    "DelayMarginResult",
    "PlantFactory",
    "ControllerFactory",
    "twin_factory",
    "registry_factory",
    "loop_delay_periods",
    "check_delay",
    "delay_margin",
]

#: Default cap of the extra delay searched, periods.
MAX_EXTRA_PERIODS = 4

#: ``make_plant(seed, extra_delay_periods) -> Plant``.
PlantFactory = Callable[[int, int], Any]
#: ``make_controller(plant) -> Controller`` (a fresh controller for that plant's limits).
ControllerFactory = Callable[[Any], Any]


@dataclass(frozen=True)
class MarginCriteria:
    """What "stable at an extra delay" asks (module docstring).

    Attributes
    ----------
    max_rmse_ratio : float
        Largest RMSE at the extra delay, times the RMSE at the design delay.
    settle_within_s : float
        Time within which every step's error enters its band and stays, s.
    band_fraction : float
        Band as a share of the step's size.
    band_min_N : float
        Smallest band, N.
    settle_filter_s : float
        Length of the error's trailing mean the settling is judged on, s.
    """

    max_rmse_ratio: float = 2.0
    settle_within_s: float = 1.0
    band_fraction: float = SETTLE_BAND_FRACTION
    band_min_N: float = SETTLE_BAND_MIN_N
    settle_filter_s: float = SETTLE_FILTER_S

    def __post_init__(self) -> None:
        for name in ("max_rmse_ratio", "settle_within_s", "band_min_N"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{name} must be positive, got {v!r}")
        if not (np.isfinite(self.band_fraction) and self.band_fraction >= 0):
            raise InputError(f"band_fraction must be >= 0, got {self.band_fraction!r}")

    def describe(self) -> str:
        """One line stating the criteria."""
        return (f"at each extra delay, on every reference and seed: finite readings within the "
                f"stroke, RMSE (mean of the ends, mean over the seeds) <= "
                f"{self.max_rmse_ratio:g}x the design delay's, every step's error within "
                f"max({100 * self.band_fraction:g} % of the step, {self.band_min_N:g} N) "
                f"(its {1e3 * self.settle_filter_s:g} ms trailing mean) from "
                f"{self.settle_within_s:g} s after it to the next step")


@dataclass(frozen=True)
class ReferenceCheck:
    """One reference at one extra delay, over the seeds.

    Attributes
    ----------
    reference : str
    extra_delay_periods : int
    rmse_N : list of float, length 2
        RMSE of the measured force per end, mean over the seeds, N (inf for a run that left
        the finite range or the stroke).
    rmse_mean_N : float
        Mean of the two ends, N.
    rmse_ratio : float
        ``rmse_mean_N`` over the same at the design delay (1 at the design delay).
    worst_settling_time_s : float or None
        Longest settling time over the steps, ends and seeds, s (nan: a step never settled;
        None: the reference has no step).
    settles : bool
        Every step settled within the criteria's time (true without a step).
    finite : bool
        Every run finite and within the stroke.
    passes : bool
        ``finite and settles and rmse_ratio <= max_rmse_ratio``.
    """

    reference: str
    extra_delay_periods: int
    rmse_N: list[float]
    rmse_mean_N: float
    rmse_ratio: float
    worst_settling_time_s: float | None
    settles: bool
    finite: bool
    passes: bool


@dataclass(frozen=True)
class DelayMarginResult:
    """Outcome of :func:`delay_margin`.

    Attributes
    ----------
    design_loop_delay_periods : int or None
        The plant's own loop delay ``d`` (None where the factory does not say).
    checks : dict
        ``{extra_delay_periods: {reference: ReferenceCheck}}``, from 0 (the design delay).
    margin_periods : int
        The delay margin (module docstring).
    capped : bool
        Every extra delay searched passed (the margin is at least ``margin_periods``).
    max_extra_periods : int
        The cap searched.
    criteria : MarginCriteria
    """

    design_loop_delay_periods: int | None
    checks: dict[int, dict[str, ReferenceCheck]]
    margin_periods: int
    capped: bool
    max_extra_periods: int
    criteria: MarginCriteria = field(default_factory=MarginCriteria)

    @property
    def design_passes(self) -> bool:
        """The loop passes at its design delay (finite, within the stroke, steps settled)."""
        return self.passes(0)

    def passes(self, extra_delay_periods: int) -> bool:
        """Whether the loop is stable at that extra delay (every reference passes)."""
        return all(c.passes for c in self.checks[extra_delay_periods].values())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the margin, the criteria and every check (keys ``"+e"``); a value that is
        not finite is ``None`` (an RMSE of a run that left the finite range or the stroke, the
        settling time of a step that never settled: its ``settles`` is false)."""
        return jsonable({
            "design_loop_delay_periods": self.design_loop_delay_periods,
            "margin_periods": self.margin_periods,
            "capped": self.capped,
            "max_extra_periods": self.max_extra_periods,
            "criteria": {**asdict(self.criteria), "statement": self.criteria.describe()},
            "design_passes": self.design_passes,
            "extra_delay": {
                f"+{e}": {"passes": self.passes(e),
                          "references": {r: asdict(c) for r, c in refs.items()}}
                for e, refs in self.checks.items()
            },
        })


def loop_delay_periods(params: PlantParams) -> int:
    """The twin's loop delay ``d``, periods (:attr:`PlantParams.loop_delay_periods`)."""
    return params.loop_delay_periods


def twin_factory(params: PlantParams) -> PlantFactory:
    """``make_plant(seed, extra_delay_periods)``: the twin of ``params`` with
    ``extra_delay_periods`` more periods of its command delay line."""

    def make(seed: int, extra_delay_periods: int) -> FlexurePrinterTwin:
        p = replace(params, command_delay_periods=params.command_delay_periods
                    + int(extra_delay_periods))
        return FlexurePrinterTwin(p, seed=seed)

    make.design_loop_delay_periods = loop_delay_periods(params)  # type: ignore[attr-defined]
    return make


def registry_factory(name: str, *, model: Any = None,
                     config: dict | None = None) -> ControllerFactory:
    """``make_controller(plant)``: the registry's controller ``name`` (its defaults, or
    ``config`` over them) with the plant's input limits and control period."""

    def make(plant: Any) -> Any:
        return make_controller(name, model=model, config=config,
                               input_limits_V=np.asarray(plant.input_limits_V).tolist(),
                               control_period_s=float(plant.control_period_s))

    return make


def _run(make_controller_: ControllerFactory, make_plant: PlantFactory, reference: str,
         seed: int, extra: int, duration_s: float | None, settle_s: float,
         criteria: MarginCriteria) -> tuple[np.ndarray, list[dict], bool]:
    plant = make_plant(seed, extra)
    res = simulate_closed_loop(plant, make_controller_(plant), make_reference(reference),
                               duration_s, seed=seed, settle_s=settle_s)
    ok = bool(np.all(np.isfinite(res.y_N))) and "stroke_limit" not in getattr(plant, "faults", ())
    steps = step_settling(res.time_s, res.y_N, res.reference_N,
                          band_fraction=criteria.band_fraction, band_min_N=criteria.band_min_N,
                          filter_s=criteria.settle_filter_s)
    return rmse_N(res), steps, ok


def check_delay(make_controller: ControllerFactory, make_plant: PlantFactory,
                extra_delay_periods: int, *, references: Sequence[str] = REFERENCE_NAMES,
                seeds: Sequence[int] = (0,), duration_s: float | None = 10.0,
                settle_s: float = 1.0, criteria: MarginCriteria | None = None,
                nominal_rmse_N: dict[str, float] | None = None,
                on_run: Callable[[str, int, int], None] | None = None,
                ) -> dict[str, ReferenceCheck]:
    """The checks of one extra delay (module docstring), per reference.

    Parameters
    ----------
    make_controller : callable
        ``make_controller(plant) -> Controller``.
    make_plant : callable
        ``make_plant(seed, extra_delay_periods) -> Plant``.
    extra_delay_periods : int
        Periods added to the plant's delay (0: the design delay).
    references : sequence of str
        Names of :func:`flexmpc.sim.make_reference`.
    seeds : sequence of int
    duration_s : float or None
        Record length of each run, s (None: each reference's own).
    settle_s : float
        Unrecorded closed-loop settling on the reference's first value, s.
    criteria : MarginCriteria, optional
    nominal_rmse_N : dict, optional
        ``{reference: rmse_mean_N}`` at the design delay, the ratio's denominator (required
        for ``extra_delay_periods > 0``).
    on_run : callable, optional
        ``on_run(reference, seed, extra_delay_periods)`` after each run.

    Returns
    -------
    dict
        ``{reference: ReferenceCheck}``.
    """
    criteria = criteria or MarginCriteria()
    extra = int(extra_delay_periods)
    if extra < 0:
        raise InputError(f"extra_delay_periods must be >= 0, got {extra_delay_periods!r}")
    if extra > 0 and nominal_rmse_N is None:
        raise InputError("an extra delay's check needs the design delay's RMSE (nominal_rmse_N)")
    if not references or not seeds:
        raise InputError("the delay check needs at least one reference and one seed")
    out: dict[str, ReferenceCheck] = {}
    for ref in references:
        rmses, settle_times, all_ok = [], [], True
        for seed in seeds:
            rmse, steps, ok = _run(make_controller, make_plant, ref, int(seed), extra,
                                   duration_s, settle_s, criteria)
            all_ok = all_ok and ok
            rmses.append(rmse if ok else np.full(2, np.inf))
            settle_times += [s["settling_time_s"] for s in steps]
            if on_run is not None:
                on_run(ref, int(seed), extra)
        rmse = np.mean(rmses, axis=0)
        mean = float(np.mean(rmse))
        ratio = 1.0 if extra == 0 else mean / float(nominal_rmse_N[ref])  # type: ignore[index]
        settle_arr = np.asarray(settle_times, dtype=float)
        settles = bool(np.all(settle_arr <= criteria.settle_within_s + 1e-9))
        worst = (None if settle_arr.size == 0 else
                 float("nan") if np.any(np.isnan(settle_arr)) else float(np.max(settle_arr)))
        passes = all_ok and settles and (extra == 0 or ratio <= criteria.max_rmse_ratio)
        out[ref] = ReferenceCheck(ref, extra, rmse.tolist(), mean, float(ratio), worst,
                                  settles, all_ok, bool(passes))
    return out


def delay_margin(make_controller: ControllerFactory, plant: PlantParams | PlantFactory, *,
                 references: Sequence[str] = REFERENCE_NAMES, seeds: Sequence[int] = (0,),
                 max_extra_periods: int = MAX_EXTRA_PERIODS, duration_s: float | None = 10.0,
                 settle_s: float = 1.0, criteria: MarginCriteria | None = None,
                 stop_at_failure: bool = False,
                 on_run: Callable[[str, int, int], None] | None = None) -> DelayMarginResult:
    """The delay margin of a controller on a plant (definitions in the module docstring).

    Runs every reference on every seed at the design delay and at ``+1, ..., +max_extra``
    periods (``len(references) * len(seeds) * (max_extra + 1)`` closed-loop runs, fewer with
    ``stop_at_failure``).

    Parameters
    ----------
    make_controller : callable
        ``make_controller(plant) -> Controller``, e.g. :func:`registry_factory`.
    plant : PlantParams or callable
        The twin's parameters (:func:`twin_factory`), or ``make_plant(seed,
        extra_delay_periods) -> Plant``.
    references : sequence of str
    seeds : sequence of int
    max_extra_periods : int
        Cap of the extra delay searched, periods (1..10).
    duration_s : float or None
        Record length of each run, s (None: each reference's own).
    settle_s : float
        Unrecorded closed-loop settling before each record, s.
    criteria : MarginCriteria, optional
    stop_at_failure : bool
        Stop after the first extra delay that fails (the margin is then known; the larger
        delays are left out of ``checks``).
    on_run : callable, optional
        ``on_run(reference, seed, extra_delay_periods)`` after each run (a progress bar).

    Returns
    -------
    DelayMarginResult
    """
    criteria = criteria or MarginCriteria()
    if isinstance(max_extra_periods, bool) or not isinstance(max_extra_periods, int) \
            or not 1 <= max_extra_periods <= 10:
        raise InputError(f"max_extra_periods must be an integer in 1..10, got "
                         f"{max_extra_periods!r}")
    make_plant = twin_factory(plant) if isinstance(plant, PlantParams) else plant
    kw = dict(references=tuple(references), seeds=tuple(seeds), duration_s=duration_s,
              settle_s=settle_s, criteria=criteria, on_run=on_run)
    checks = {0: check_delay(make_controller, make_plant, 0, **kw)}
    nominal = {r: c.rmse_mean_N for r, c in checks[0].items()}
    margin, failed = 0, not all(c.passes for c in checks[0].values())
    for extra in range(1, max_extra_periods + 1):
        if failed and stop_at_failure:
            break
        checks[extra] = check_delay(make_controller, make_plant, extra,
                                    nominal_rmse_N=nominal, **kw)
        ok = all(c.passes for c in checks[extra].values())
        if ok and not failed:
            margin = extra
        failed = failed or not ok
    return DelayMarginResult(getattr(make_plant, "design_loop_delay_periods", None), checks,
                             margin, not failed, max_extra_periods, criteria)
