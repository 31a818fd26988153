"""References as JSON specs (so that a task's arguments stay plain data) and back."""

from __future__ import annotations

from typing import Any

from flexmpc.experiments.config import ReproduceConfig
from flexmpc.sim import RampReference, SineReference, StepReference
from flexmpc.sim.references import reference_from_spec

__all__ = ["reference_specs", "make_reference_from_spec"]


def reference_specs(config: ReproduceConfig) -> dict[str, dict[str, Any]]:
    """The step, ramp and sine references of Tables II and IV (Figs. 9-11) as JSON specs
    (:meth:`flexmpc.sim.Reference.to_spec`)."""
    refs = {
        "step": StepReference(levels_N=tuple(config.step_levels_N), hold_s=config.step_hold_s),
        "ramp": RampReference(low_N=config.ramp_low_N, high_N=config.ramp_high_N,
                              hold_s=config.ramp_hold_s, ramp_s=config.ramp_ramp_s),
        "sine": SineReference(mean_N=config.sine_mean_N, amplitude_N=config.sine_amplitude_N,
                              frequency_Hz=config.sine_frequency_Hz,
                              duration_s=config.sine_duration_s),
    }
    return {name: ref.to_spec() for name, ref in refs.items()}


def make_reference_from_spec(spec: dict[str, Any]) -> Any:
    """A :mod:`flexmpc.sim` reference from its JSON spec (``{"kind": ..., parameters}``;
    :func:`flexmpc.sim.references.reference_from_spec`)."""
    return reference_from_spec(spec)
