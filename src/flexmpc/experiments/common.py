"""The experiments' helpers under their former common name (each now in its own module:
``paper``, ``records``, ``model_spec``, ``plants``, ``reference_specs``, ``controllers``,
``closed_loop``); new code imports from those."""

from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.controllers import (
    available_controllers,
    baseline_settings,
    build_controller,
    controller_available,
    mpc_settings,
    pid_gains_document,
)
from flexmpc.experiments.model_spec import ModelSpec, narx_config, resolve_model
from flexmpc.experiments.paper import PaperValues, paper_values
from flexmpc.experiments.plants import SIMULATION_PLANT, PressureRecorder, make_plant
from flexmpc.experiments.records import round_list, unavailable
from flexmpc.experiments.reference_specs import make_reference_from_spec, reference_specs

__all__ = [
    "PaperValues",
    "paper_values",
    "round_list",
    "unavailable",
    "ModelSpec",
    "narx_config",
    "resolve_model",
    "SIMULATION_PLANT",
    "PressureRecorder",
    "make_plant",
    "pid_gains_document",
    "baseline_settings",
    "make_reference_from_spec",
    "reference_specs",
    "available_controllers",
    "build_controller",
    "controller_available",
    "mpc_settings",
    "closed_loop",
]
