"""The registered controllers as the experiments build them: names, MPC settings, limits of
the plant."""

from __future__ import annotations

from typing import Any

import numpy as np

from flexmpc.control import registry
from flexmpc.control.registry import make_controller
from flexmpc.errors import InputError
from flexmpc.experiments.model_spec import resolve_model
from flexmpc.tuning.pid_tuner import load_gains

__all__ = [
    "available_controllers",
    "controller_available",
    "mpc_settings",
    "build_controller",
    "pid_gains_document",
    "baseline_settings",
]


def available_controllers() -> tuple[str, ...]:
    """Names the controller registry offers now."""
    return registry.CONTROLLER_NAMES


def controller_available(name: str) -> bool:
    """Whether ``name`` is a registered controller."""
    return name in available_controllers()


def mpc_settings(
    M: int | None = None, P: int | None = None, lam: float | None = None,
    iterations: int | None = None, *, paper_cost_of: str | None = None,
) -> dict[str, Any]:
    """The ``[controller]`` settings that set the MPC's horizons, weight and iterations.

    Keys left ``None`` keep the controller's defaults (the paper's M = 2, P = 7); with
    ``paper_cost_of`` a controller's name, they start from that controller on the paper's cost
    (4), lambda = 0.1 (:func:`flexmpc.control.registry.paper_cost_overrides`).
    """
    out: dict[str, Any] = dict(registry.paper_cost_overrides(paper_cost_of)
                               if paper_cost_of is not None else {})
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


def pid_gains_document(config: Any) -> dict[str, Any]:
    """The gains document of the PID baselines a reproduction uses (``config.pid_gains`` or
    the shipped one)."""
    if getattr(config, "pid_gains", None) is not None:
        return config.pid_gains
    return load_gains("fast")


def baseline_settings(config: Any, controller: str) -> dict[str, Any] | None:
    """The ``[controller]`` settings of ``pid`` / ``pid-ff`` / ``pid-2dof`` given by
    ``config.pid_gains`` (None: the registry's defaults, which are the shipped gains)."""
    if getattr(config, "pid_gains", None) is None or controller not in registry.PID_CONTROLLERS:
        return None
    entry = config.pid_gains["controllers"].get(controller)
    return None if entry is None else dict(entry["gains"])
