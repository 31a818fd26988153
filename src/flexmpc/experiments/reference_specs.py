"""References as JSON specs (so that a task's arguments stay plain data) and back."""

from __future__ import annotations

from typing import Any

from flexmpc.errors import InputError
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.sim import ConstantReference, RampReference, SineReference, StepReference

__all__ = ["reference_specs", "make_reference_from_spec"]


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
