"""Closed-loop simulation, reference signals and metrics."""

# The re-exports below repeat names of the modules' own __all__: deliberate, the package's
# public face.

from flexmpc.sim.closed_loop import TRACE_COLUMNS, SimResult, simulate_closed_loop
from flexmpc.sim.references import (
    ConstantReference,
    ProfileReference,
    RampReference,
    Reference,
    SineReference,
    StepReference,
    make_reference,
)

__all__ = ["TRACE_COLUMNS", "SimResult", "simulate_closed_loop", "Reference", "ConstantReference",
           "StepReference", "RampReference", "SineReference", "ProfileReference", "make_reference"]
