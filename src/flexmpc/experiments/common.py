"""Helpers shared by the experiments: the identified model, twins, references, closed loops.

Everything here is a plain function of JSON-ready arguments and a seed, so that it runs the same
in this process and in a dask worker.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

from flexmpc._json import jsonable
from flexmpc.errors import InputError
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.sim.metrics import STEADY_STATE_WINDOW_S, summary
from flexmpc.tuning.pid_tuner import load_gains

__all__ = [
    "paper_values",
    "narx_config",
    "PressureRecorder",
    "ModelSpec",
    "resolve_model",
    "make_plant",
    "pid_gains_document",
    "baseline_settings",
    "make_reference_from_spec",
    "reference_specs",
    "controller_available",
    "available_controllers",
    "build_controller",
    "mpc_settings",
    "closed_loop",
    "unavailable",
    "round_list",
    "PaperValues",
    "SIMULATION_PLANT",
    "MPC_CONTROLLERS",
]

#: Controllers that take the MPC settings (horizons, move weight, iterations).
MPC_CONTROLLERS = ("nnmpc", "adaptive", "adaptive-gd", "adaptive-paper", "adaptive-terminal",
                   "full-update", "robust", "nnmpc-gn")

PaperValues = dict[str, Any]

#: The twin of the paper's simulations (Tables II-III, Fig. 8): no runout, tension ripple,
#: drift or noise, and no quantisation.
SIMULATION_PLANT: dict[str, Any] = {"disturbances": False, "loadcell_resolution_N": 0.0}

#: Decimals kept for traces in ``results.json`` (0.1 mN, 10 uV): far below the load cell's
#: 30 mN resolution, and it keeps the file small.
TRACE_DECIMALS = 5


@functools.lru_cache(maxsize=1)
def _paper_values_text() -> str:
    return resources.files("flexmpc.data").joinpath("paper_values.json").read_text("utf-8")


def paper_values() -> PaperValues:
    """The paper's published values with the citation (``flexmpc/data/paper_values.json``)."""
    return json.loads(_paper_values_text())


def round_list(a: Any, decimals: int = TRACE_DECIMALS) -> Any:
    """``a`` as nested lists of floats rounded to ``decimals`` (non-finite values become None)."""
    return jsonable(np.round(np.asarray(a, dtype=float), decimals))


def unavailable(reason: str) -> dict[str, Any]:
    """The record of a part that could not run (e.g. a controller not registered)."""
    return {"status": "unavailable", "reason": reason}


# ------------------------------------------------------------------------------------- model
@dataclass(frozen=True)
class ModelSpec:
    """An identified ``NarxNet`` as plain arrays, for shipping to worker processes.

    Workers rebuild the network with :meth:`to_model`; only this module has to be importable to
    unpickle it (no class of the identification package travels).

    Attributes
    ----------
    config : dict
        The ``NarxConfig`` fields.
    w1, b1, w2, b2 : ndarray
        Weights and biases, scaled units.
    u_min_V, u_max_V, y_min_N, y_max_N : ndarray, shape (2,)
        The scaling ranges.
    """

    config: dict
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    u_min_V: np.ndarray
    u_max_V: np.ndarray
    y_min_N: np.ndarray
    y_max_N: np.ndarray

    @classmethod
    def from_model(cls, model: Any) -> ModelSpec:
        """The spec of a fitted ``NarxNet``."""
        w1, b1, w2, b2 = (np.array(a, dtype=float) for a in model.weights_)
        sc = model.scaler_
        return cls(dataclasses.asdict(model.config), w1, b1, w2, b2,
                   np.array(sc.u_min_), np.array(sc.u_max_), np.array(sc.y_min_),
                   np.array(sc.y_max_))

    def to_model(self) -> Any:
        """The ``NarxNet`` again."""
        from flexmpc.ident import MinMaxScaler, NarxConfig, NarxNet

        scaler = MinMaxScaler.from_ranges(self.u_min_V, self.u_max_V, self.y_min_N, self.y_max_N)
        return NarxNet.from_weights(NarxConfig(**self.config), (self.w1, self.b1, self.w2, self.b2),
                                    scaler)


def resolve_model(model: Any) -> Any:
    """A ``NarxNet`` from a :class:`ModelSpec` (anything else is returned as it is)."""
    return model.to_model() if isinstance(model, ModelSpec) else model


def narx_config(config: ReproduceConfig) -> Any:
    """The ``NarxConfig`` of the identification: the package defaults, seeded, with the
    restarts and iterations of ``config`` where it sets them."""
    import dataclasses

    from flexmpc.ident import NarxConfig

    changes: dict[str, Any] = {"seed": config.seed}
    if config.ident_restarts is not None:
        changes["restarts"] = config.ident_restarts
    if config.ident_max_iter is not None:
        changes["max_iter"] = config.ident_max_iter
    return dataclasses.replace(NarxConfig(), **changes)


# ------------------------------------------------------------------------------------- plant
def pid_gains_document(config: Any) -> dict[str, Any]:
    """The gains document of the PID baselines a reproduction uses (``config.pid_gains`` or
    the shipped one)."""
    if getattr(config, "pid_gains", None) is not None:
        return config.pid_gains
    return load_gains("fast")


def baseline_settings(config: Any, controller: str) -> dict[str, Any] | None:
    """The ``[controller]`` settings of ``pid`` / ``pid-ff`` given by ``config.pid_gains``
    (None: the registry's defaults, which are the shipped gains)."""
    if getattr(config, "pid_gains", None) is None or controller not in ("pid", "pid-ff"):
        return None
    entry = config.pid_gains["controllers"].get(controller)
    return None if entry is None else dict(entry["gains"])


def make_plant(overrides: dict[str, Any] | None = None, seed: int = 0) -> Any:
    """The twin with ``PlantParams`` keys ``overrides`` changed from the nominal values."""
    from flexmpc.plant import FlexurePrinterTwin, PlantParams

    params = PlantParams.from_mapping(dict(overrides or {}))
    return FlexurePrinterTwin(params, seed=seed)


class PressureRecorder:
    """A ``Plant`` that passes everything to a twin and records its pressure across the width.

    Parameters
    ----------
    twin : FlexurePrinterTwin
    every_steps : int
        Record after every this many periods (and at reset).

    Attributes
    ----------
    time_s : list of float
        Times of the records, s.
    pressure_MPa : list of ndarray, shape (n_strips,)
        Pressure of each strip from the inner to the outer edge, MPa.
    web_mm : list of float
        Printed length at each record (integral of the web speed), mm.
    """

    def __init__(self, twin: Any, every_steps: int) -> None:
        self.twin = twin
        self.every_steps = int(every_steps)
        self.control_period_s = twin.control_period_s
        self.input_names = twin.input_names
        self.output_names = twin.output_names
        self.input_limits_V = twin.input_limits_V
        self._k = 0
        self.time_s: list[float] = []
        self.pressure_MPa: list[np.ndarray] = []

    @property
    def initial_command_V(self) -> np.ndarray:
        return self.twin.initial_command_V

    @property
    def true_contact_force_N(self) -> np.ndarray:
        return self.twin.true_contact_force_N

    def _record(self) -> None:
        self.time_s.append(self._k * self.control_period_s)
        self.pressure_MPa.append(self.twin.pressure_profile_MPa())

    def reset(self, *, seed: int | None = None) -> np.ndarray:
        y = self.twin.reset(seed=seed)
        self._k = 0
        self.time_s, self.pressure_MPa = [], []
        self._record()
        return y

    def step(self, u: np.ndarray) -> np.ndarray:
        y = self.twin.step(u)
        self._k += 1
        if self._k % self.every_steps == 0:
            self._record()
        return y


# --------------------------------------------------------------------------------- references
def reference_specs(config: ReproduceConfig) -> dict[str, dict[str, Any]]:
    """The step, ramp and sine references of Tables II and IV (Figs. 9-11) as JSON specs."""
    return {
        "step": {"kind": "step", "levels_N": list(config.step_levels_N),
                 "hold_s": config.step_hold_s},
        "ramp": {"kind": "ramp", "low_N": config.ramp_low_N, "high_N": config.ramp_high_N,
                 "hold_s": config.ramp_hold_s, "ramp_s": config.ramp_ramp_s},
        "sine": {"kind": "sine", "mean_N": config.sine_mean_N,
                 "amplitude_N": config.sine_amplitude_N,
                 "frequency_Hz": config.sine_frequency_Hz,
                 "duration_s": config.sine_duration_s},
    }


def make_reference_from_spec(spec: dict[str, Any]) -> Any:
    """A :mod:`flexmpc.sim` reference from its JSON spec (``{"kind": ..., parameters}``)."""
    from flexmpc.sim import ConstantReference, RampReference, SineReference, StepReference

    kinds = {"step": StepReference, "ramp": RampReference, "sine": SineReference,
             "constant": ConstantReference}
    kind = spec.get("kind")
    if kind not in kinds:
        raise InputError(f"reference kind must be one of {', '.join(kinds)}, got {kind!r}")
    params = {k: v for k, v in spec.items() if k != "kind"}
    if kind == "step":
        params["levels_N"] = tuple(params.get("levels_N", ()))
    if kind == "constant" and isinstance(params.get("level_N"), list):
        params["level_N"] = tuple(params["level_N"])
    return kinds[kind](**params)


# ------------------------------------------------------------------------------- controllers
def available_controllers() -> tuple[str, ...]:
    """Names the controller registry offers now."""
    from flexmpc.control import registry

    return tuple(getattr(registry, "CONTROLLER_NAMES", ()))


def controller_available(name: str) -> bool:
    """Whether ``name`` is a registered controller."""
    return name in available_controllers()


def mpc_settings(
    M: int | None = None, P: int | None = None, lam: float | None = None,
    iterations: int | None = None,
) -> dict[str, Any]:
    """The ``[controller]`` settings that set the MPC's horizons, weight and iterations.

    Keys left ``None`` keep the controller's defaults (the paper's M = 2, P = 7, lambda = 0.1).
    """
    out: dict[str, Any] = {}
    if M is not None:
        out["control_horizon_steps"] = int(M)
    if P is not None:
        out["prediction_horizon_steps"] = int(P)
    if lam is not None:
        out["move_weight"] = float(lam)
    if iterations is not None:
        out["iterations"] = int(iterations)
    return out


def build_controller(name: str, model: Any, settings: dict[str, Any] | None = None,
                     plant: Any = None) -> Any:
    """``flexmpc.control.registry.make_controller(name, model=model, config=settings)``, with
    the input limits and control period of ``plant`` where one is given.

    Raises
    ------
    InputError
        If ``name`` is not registered (the message lists those that are).
    """
    from flexmpc.control.registry import make_controller

    if not controller_available(name):
        raise InputError(
            f"controller {name!r} is not registered; available: {', '.join(available_controllers())}"
        )
    model = resolve_model(model)
    options: dict[str, Any] = {}
    if plant is not None:
        options["input_limits_V"] = np.asarray(plant.input_limits_V).tolist()
        options["control_period_s"] = float(plant.control_period_s)
    return make_controller(name, model=model, config=dict(settings or {}) or None, **options)


# -------------------------------------------------------------------------------- closed loop
def closed_loop(
    controller: str,
    model: Any,
    reference: dict[str, Any],
    *,
    seed: int,
    duration_s: float | None = None,
    plant: dict[str, Any] | None = None,
    settings: dict[str, Any] | None = None,
    skip_s: float = 0.0,
    trace_every_steps: int = 0,
    pressure_every_steps: int = 0,
    late_s: float = STEADY_STATE_WINDOW_S,
) -> dict[str, Any]:
    """One closed-loop run on the twin, summarised as a JSON-ready dict.

    Parameters
    ----------
    controller : str
        Registered controller name.
    model : NarxNet
        The identified model.
    reference : dict
        Reference spec (:func:`make_reference_from_spec`).
    seed : int
        Seed of the twin (noise, runout phases).
    duration_s : float, optional
        Simulated time, s (default: the reference's length).
    plant : dict, optional
        ``PlantParams`` keys changed from the nominal twin.
    settings : dict, optional
        The controller's ``[controller]`` settings.
    skip_s : float
        Start-up left out of the RMSEs, s.
    trace_every_steps : int
        Keep every this many samples of the trace (0: no trace).
    pressure_every_steps : int
        Record the pressure across the width every this many periods (0: not at all).
    late_s : float
        Length of the final window of the steady-state and input-travel figures, s.

    Returns
    -------
    dict
        The run's :func:`flexmpc.sim.metrics.summary` (``late_s`` its final window, with the
        twin's amplifier limits), ``faults`` and ``wall_s``; the trace (``trace``: time_s,
        y_N, reference_N, u_V, true_force_N) and the pressure map (``pressure``: time_s,
        pressure_MPa) when asked for; ``diverged`` with the reason if the run stopped on a
        non-finite value.
    """
    from flexmpc.sim import simulate_closed_loop

    t0 = time.perf_counter()
    twin = make_plant(plant, seed=seed)
    target: Any = PressureRecorder(twin, pressure_every_steps) if pressure_every_steps else twin
    ctrl = build_controller(controller, model, settings, plant=twin)
    ref = make_reference_from_spec(reference)
    try:
        res = simulate_closed_loop(target, ctrl, ref, duration_s, seed=seed)
    except (ValueError, ArithmeticError) as exc:
        if isinstance(exc, InputError) and "duration" in str(exc):
            raise
        return {
            "finite": False, "diverged": f"{type(exc).__name__}: {exc}",
            "rmse_N": [None, None], "rmse_mean_N": None, "faults": list(twin.faults),
            "wall_s": time.perf_counter() - t0,
        }
    out = summary(res, skip_s=skip_s, window_s=late_s, limits_V=twin.input_limits_V)
    out["faults"] = list(twin.faults)
    out["wall_s"] = time.perf_counter() - t0
    if trace_every_steps:
        k = slice(None, None, int(trace_every_steps))
        out["trace"] = {
            "time_s": round_list(res.time_s[k], 4),
            "y_N": round_list(res.y_N[k]),
            "reference_N": round_list(res.reference_N[k]),
            "u_V": round_list(res.u_V[k]),
            "true_force_N": None if res.true_force_N is None else round_list(res.true_force_N[k]),
        }
    if pressure_every_steps:
        out["pressure"] = {
            "time_s": round_list(target.time_s, 4),
            "pressure_MPa": round_list(np.array(target.pressure_MPa), 6),
            "strip_positions_mm": round_list(twin.strip_positions_mm, 3),
            "contact_width_mm": twin.params.contact_width_mm,
            "web_speed_mm_per_s": twin.params.web_speed_mm_per_s,
        }
    return out
