"""Settings of the reproduction: one frozen dataclass, with a quick and a full preset."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from flexmpc.control.specs import TABLE4_CONTROLLERS
from flexmpc.errors import InputError
from flexmpc.plant.params import PLANT_VARIANTS
from flexmpc.plant.spec import resolve_plant

__all__ = ["ReproduceConfig", "quick_config", "full_config", "one_revolution_s"]

#: Print-roller radius of the nominal twin, mm (``PlantParams.print_roller_radius_mm``).
_PRINT_ROLLER_RADIUS_MM = 27.0


def one_revolution_s(web_speed_mm_per_s: float = 1.0) -> float:
    """Time of one print-roller revolution at ``web_speed_mm_per_s``, s (169.6 s at 1 mm/s)."""
    return 2.0 * math.pi * _PRINT_ROLLER_RADIUS_MM / web_speed_mm_per_s


def _check_positive(name: str, value: Any, *, integer: bool = False) -> None:
    if integer:
        ok = isinstance(value, int) and not isinstance(value, bool) and value > 0
        kind = "a positive integer"
    else:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0
        kind = "a positive number"
    if not ok:
        raise InputError(f"{name} must be {kind}, got {value!r}")


def _check_int_tuple(name: str, value: Any, low: int, high: int) -> None:
    ok = isinstance(value, tuple) and len(value) > 0 and all(
        isinstance(v, int) and not isinstance(v, bool) and low <= v <= high for v in value
    )
    if not ok or list(value) != sorted(set(value)):
        raise InputError(
            f"{name} must be a non-empty increasing tuple of integers in [{low}, {high}], "
            f"got {value!r}"
        )


@dataclass(frozen=True)
class ReproduceConfig:
    """Everything that sizes the reproduction; validated at construction.

    Durations are simulated seconds; the twin's control period is 10 ms.  Use
    :func:`quick_config` or :func:`full_config` and :func:`dataclasses.replace` for variants.

    Parameters
    ----------
    name : str
        ``"quick"``, ``"full"`` or a user's label (recorded in ``results.json``).
    seed : int
        Base seed; every task's seed is derived from it and the task's key
        (:func:`flexmpc.experiments.sweep.task_seed`).
    ident_samples : int
        Pulse-train samples of the identification (paper: 50,000).
    ident_restarts, ident_max_iter : int or None
        Levenberg-Marquardt restarts and iterations of the NARX fit (None: the defaults of
        ``NarxConfig``, as ``flexmpc identify`` uses).
    table1_models : tuple of str
        Comparison models of Table I besides the NN (those the identification package offers).
    table1_gp_subset : int
        Training samples the kernel models (GP, MSVR, SVR) condition on (cost grows as n^3).
    table1_gmr_subset : int or None
        Training samples of the Gaussian mixture's EM (None: all).
    grid_M, grid_P : tuple of int
        Control and prediction horizons of Tables II and VI (cells with M > P are skipped).
    grid_controller : str
        Controller of the M x P sweep (the proposed method, ``adaptive``).
    step_levels_N, step_hold_s : step reference (paper Fig. 9)
    ramp_low_N, ramp_high_N, ramp_hold_s, ramp_ramp_s : ramp reference (Fig. 10)
    sine_mean_N, sine_amplitude_N, sine_frequency_Hz, sine_duration_s : sine reference (Fig. 11)
    lambdas : tuple of float
        Input-move weights of Table III.
    table3_step_N : (float, float)
        The step of Table III, from and to, N; each level held ``table3_hold_s``.
    table3_hold_s : float
    fig8_duration_s : float
        Length of the Fig. 8 runs on the mismatched plant.
    fig8_plant : dict
        Plant parameters of the mismatch of Fig. 8 (``PlantParams`` keys).
    table4_controllers : tuple of str
        Controllers of Table IV (every registered one that is listed; default: those whose
        spec says so, :data:`flexmpc.control.specs.TABLE4_CONTROLLERS`).
    table4_seeds : int
        Twin seeds (noise and runout phases) each Table IV cell runs on, the same for every
        controller; its cells are the mean and spread over them and its verdict the paired rule
        (:func:`flexmpc.sim.paired.paired_verdict`; full 5, quick 3).
    fig12_duration_s : float
        Length of the constant-force run of Figs. 12-13 (full: one revolution at 1 mm/s).
    pressure_every_steps : int
        The pressure profile across the width is recorded every this many periods.
    table5_duration_s : float
        Length of the 15 N print of Table V (full: the 88.9 mm pattern at 1 mm/s).
    timing_steps : int
        Controller steps timed per M x P cell (Tables VI-VII); the median is reported.
    timing_M, timing_P : tuple of int
        Grid of the timing table.
    mc_draws : int
        Plant variants of the Monte Carlo.
    mc_duration_s : float
        Length of each Monte Carlo run (constant 12 N).
    mc_controllers : tuple of str
    speed_sweep_mm_per_s : tuple of float
        Web speeds at which ``adaptive`` is run to find the highest that holds 0.075 N.
    speed_duration_s : float
    skip_s : float
        Start-up seconds left out of the constant-force RMSEs.
    pid_gains : dict or None
        A gains document of ``flexmpc tune-pid`` for ``pid`` / ``pid-ff`` (None: the shipped
        gains, ``flexmpc/data/pid_gains.json``).
    plant_variant : str
        The twin every experiment runs on (``flexmpc.plant.PLANT_VARIANTS``: ``fast``, the
        default twin, or ``calibrated``, with the bench's signal chain; docs/twin.md); the
        experiments' own changes (the simulation twin, the Fig. 8 mismatch, the Monte Carlo
        draws) are made to it; with :attr:`plant_params`, that twin's name (the TOML file's
        stem), which captions use.
    plant_params : dict or None
        The twin's every parameter where it is not a variant (``reproduce --plant FILE.toml``:
        ``PlantParams.to_dict()``); ``None``: the variant :attr:`plant_variant`.
    ident_lags : tuple of int
        NARX lag orders (``n_u = n_y``) to choose from by measurement
        (:func:`flexmpc.ident.select_lags`: the smallest 7-step prediction error on a
        validation part of the training record); one order: that order, no choice.
    """
    name: str = "full"
    seed: int = 0
    ident_samples: int = 50_000
    ident_restarts: int | None = None
    ident_max_iter: int | None = None
    table1_models: tuple[str, ...] = ("arx", "gp", "gmr", "msvr")
    table1_gp_subset: int = 2000
    table1_gmr_subset: int | None = None
    grid_M: tuple[int, ...] = tuple(range(1, 11))
    grid_P: tuple[int, ...] = tuple(range(1, 21))
    grid_controller: str = "adaptive"
    step_levels_N: tuple[float, ...] = (12.0, 14.0, 11.0, 13.0, 12.0)
    step_hold_s: float = 2.0
    ramp_low_N: float = 11.0
    ramp_high_N: float = 14.0
    ramp_hold_s: float = 1.5
    ramp_ramp_s: float = 3.0
    sine_mean_N: float = 12.5
    sine_amplitude_N: float = 1.5
    sine_frequency_Hz: float = 0.2
    sine_duration_s: float = 10.0
    lambdas: tuple[float, ...] = (0.01, 0.1, 1.0)
    table3_step_N: tuple[float, float] = (12.0, 14.0)
    table3_hold_s: float = 2.0
    fig8_duration_s: float = 10.0
    fig8_plant: dict = field(
        default_factory=lambda: {"flexure_stiffness_N_per_mm": 12.0, "stamp_modulus_MPa": 1.2}
    )
    table4_controllers: tuple[str, ...] = TABLE4_CONTROLLERS
    table4_seeds: int = 5
    fig12_duration_s: float = field(default_factory=one_revolution_s)
    pressure_every_steps: int = 10
    table5_duration_s: float = 88.9
    timing_steps: int = 200
    timing_M: tuple[int, ...] = tuple(range(1, 11))
    timing_P: tuple[int, ...] = tuple(range(1, 21))
    mc_draws: int = 40
    mc_duration_s: float = 10.0
    mc_controllers: tuple[str, ...] = ("pid", "pid-ff", "nnmpc", "robust", "adaptive")
    speed_sweep_mm_per_s: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0, 20.0, 40.0, 70.0, 100.0)
    speed_duration_s: float = 20.0
    skip_s: float = 1.0
    pid_gains: dict | None = None
    plant_variant: str = "fast"
    plant_params: dict | None = None
    ident_lags: tuple[int, ...] = (2, 3, 4)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"name must be a non-empty string, got {self.name!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {self.seed!r}")
        for key in ("ident_samples", "table1_gp_subset", "pressure_every_steps", "timing_steps",
                    "mc_draws", "table4_seeds"):
            _check_positive(key, getattr(self, key), integer=True)
        for key in ("ident_restarts", "ident_max_iter", "table1_gmr_subset"):
            if getattr(self, key) is not None:
                _check_positive(key, getattr(self, key), integer=True)
        if self.ident_samples < 2000:
            raise InputError(f"ident_samples must be at least 2000, got {self.ident_samples}")
        for key in ("step_hold_s", "ramp_hold_s", "ramp_ramp_s", "sine_duration_s",
                    "sine_frequency_Hz", "table3_hold_s", "fig8_duration_s", "fig12_duration_s",
                    "table5_duration_s", "mc_duration_s", "speed_duration_s"):
            _check_positive(key, getattr(self, key))
        if self.plant_params is not None:
            resolve_plant(self.plant_params, option="plant_params")
            if not (isinstance(self.plant_variant, str) and self.plant_variant.strip()):
                raise InputError(f"plant_variant must name the twin of plant_params, got "
                                 f"{self.plant_variant!r}")
        elif self.plant_variant not in PLANT_VARIANTS:
            raise InputError(f"plant_variant must be one of {', '.join(PLANT_VARIANTS)}, "
                             f"got {self.plant_variant!r}")
        _check_int_tuple("ident_lags", self.ident_lags, 1, 20)
        _check_int_tuple("grid_M", self.grid_M, 1, 50)
        _check_int_tuple("grid_P", self.grid_P, 1, 100)
        _check_int_tuple("timing_M", self.timing_M, 1, 50)
        _check_int_tuple("timing_P", self.timing_P, 1, 100)
        if not self.lambdas or any(
            not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0 for v in self.lambdas
        ):
            raise InputError(f"lambdas must be non-negative numbers, got {self.lambdas!r}")
        if not self.speed_sweep_mm_per_s or any(
            not 0 < v <= 100 for v in self.speed_sweep_mm_per_s
        ):
            raise InputError(
                "speed_sweep_mm_per_s must hold web speeds in (0, 100] mm/s, "
                f"got {self.speed_sweep_mm_per_s!r}"
            )
        if not isinstance(self.skip_s, (int, float)) or self.skip_s < 0:
            raise InputError(f"skip_s must be a non-negative number of seconds, got {self.skip_s!r}")
        if min(self.mc_duration_s, self.fig12_duration_s, self.table5_duration_s) <= self.skip_s:
            raise InputError("mc_duration_s, fig12_duration_s and table5_duration_s must exceed skip_s")

    def plant(self, overrides: dict[str, Any] | None = None) -> dict[str, Any] | None:
        """The plant of a task: ``PlantParams`` keys ``overrides`` changed from
        :attr:`plant_variant` (a ``variant`` key where it is not the default twin, read by
        :func:`flexmpc.experiments.plants.make_plant`)."""
        if self.plant_params is not None:
            return {**self.plant_params, **(overrides or {})}
        if self.plant_variant == "fast":
            return None if overrides is None else dict(overrides)
        return {"variant": self.plant_variant, **(overrides or {})}

    @property
    def grid_cells(self) -> list[tuple[int, int]]:
        """The (M, P) cells of Table II with M <= P, row by row."""
        return [(m, p) for m in self.grid_M for p in self.grid_P if m <= p]

    @property
    def timing_cells(self) -> list[tuple[int, int]]:
        """The (M, P) cells of Table VI with M <= P, row by row."""
        return [(m, p) for m in self.timing_M for p in self.timing_P if m <= p]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary of every setting."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else (dict(v) if isinstance(v, dict) else v)
        return out


def full_config(**overrides: Any) -> ReproduceConfig:
    """The full reproduction: the paper's sizes (its time: docs/performance.md)."""
    return dataclasses.replace(ReproduceConfig(), **overrides)


def quick_config(**overrides: Any) -> ReproduceConfig:
    """A short reproduction (its time: docs/performance.md): coarse grids, short runs, few draws."""
    base = ReproduceConfig(
        name="quick",
        ident_samples=15_000,
        ident_restarts=1,
        ident_max_iter=100,
        table1_gp_subset=800,
        table1_gmr_subset=4000,
        grid_M=(1, 2, 3, 5, 10),
        grid_P=(1, 2, 3, 5, 7, 10, 15, 20),
        step_levels_N=(12.0, 14.0, 11.0),
        step_hold_s=1.5,
        ramp_hold_s=0.5,
        ramp_ramp_s=1.5,
        sine_duration_s=5.0,
        table3_hold_s=1.0,
        fig8_duration_s=5.0,
        fig12_duration_s=20.0,
        pressure_every_steps=10,
        table5_duration_s=12.0,
        timing_steps=60,
        timing_M=(1, 2, 5, 10),
        timing_P=(1, 2, 7, 10, 15, 20),
        table4_seeds=3,
        mc_draws=6,
        mc_duration_s=4.0,
        speed_sweep_mm_per_s=(1.0, 5.0, 20.0, 50.0, 100.0),
        speed_duration_s=5.0,
    )
    return dataclasses.replace(base, **overrides)
