"""flexmpc: neural-network-based adaptive MPC for flexure-based roll-to-roll contact printing.

The names a user needs are importable from here (``docs/api.md`` documents each):

- the plant: :class:`FlexurePrinterTwin`, :class:`PlantParams`;
- identification: :func:`identify_on_plant`, :func:`identify_on_data`, :class:`NarxNet`,
  :class:`NarxConfig`, :class:`IdentData`, :class:`IdentResult`, :func:`read_dataset`;
- control: :func:`make_controller`;
- simulation: :func:`simulate_closed_loop`, :class:`SimResult`, the references
  (:class:`StepReference`, :class:`RampReference`, :class:`SineReference`,
  :class:`ConstantReference`, :class:`ProfileReference`, :func:`make_reference`) and the RMSE
  of a run (:func:`rmse_N`);
- files: :func:`read_run_log`, :func:`export_onnx`; errors: :class:`InputError`.

They are loaded on first use, so ``import flexmpc`` stays quick.  The Gymnasium environment is
in :mod:`flexmpc.gym` (optional extra ``gym``).

Examples
--------
>>> import flexmpc
>>> twin = flexmpc.FlexurePrinterTwin(seed=0)
>>> ident = flexmpc.identify_on_plant(twin, n_samples=4000)              # doctest: +SKIP
>>> ctrl = flexmpc.make_controller("adaptive", model=ident.model)         # doctest: +SKIP
>>> run = flexmpc.simulate_closed_loop(twin, ctrl, flexmpc.StepReference())  # doctest: +SKIP
"""

import importlib as _importlib

__version__ = "0.1.0"

#: Public name -> the module that defines it (imported on first access).
_EXPORTS: dict[str, str] = {
    "FlexurePrinterTwin": "flexmpc.plant",
    "PlantParams": "flexmpc.plant",
    "PlantParamsError": "flexmpc.plant",
    "IdentData": "flexmpc.ident",
    "IdentResult": "flexmpc.ident",
    "NarxConfig": "flexmpc.ident",
    "NarxNet": "flexmpc.ident",
    "identify_on_data": "flexmpc.ident",
    "identify_on_plant": "flexmpc.ident",
    "read_dataset": "flexmpc.ident",
    "make_controller": "flexmpc.control.registry",
    "SimResult": "flexmpc.sim",
    "simulate_closed_loop": "flexmpc.sim",
    "Reference": "flexmpc.sim",
    "ConstantReference": "flexmpc.sim",
    "StepReference": "flexmpc.sim",
    "RampReference": "flexmpc.sim",
    "SineReference": "flexmpc.sim",
    "ProfileReference": "flexmpc.sim",
    "make_reference": "flexmpc.sim",
    "rmse_N": "flexmpc.sim.metrics",
    "read_run_log": "flexmpc.runtime.runlog",
    "export_onnx": "flexmpc.codegen.onnx_narx",
    "InputError": "flexmpc.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'flexmpc' has no attribute {name!r}")
    value = getattr(_importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
