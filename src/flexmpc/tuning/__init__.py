"""Tuning of the baseline controllers by closed-loop runs on a plant (above ``control`` and
``sim`` in the layers: it runs closed loops): SIMC from a step test, and every gain of the PID
tuned in closed loop, under a delay requirement; the delay margin of any controller."""

from flexmpc.tuning.delay_margin import DelayMarginResult, MarginCriteria, delay_margin
from flexmpc.tuning.pid import PIDTuning, StepModel, simc_config, step_test, tune_pid
from flexmpc.tuning.pid_tuner import (
    PIDTuningResult,
    TuningObjective,
    gains_configs,
    load_gains,
    static_gain_matrix,
    tune_pid_gains,
)

__all__ = [
    "PIDTuning",
    "StepModel",
    "simc_config",
    "step_test",
    "tune_pid",
    "TuningObjective",
    "PIDTuningResult",
    "static_gain_matrix",
    "tune_pid_gains",
    "load_gains",
    "gains_configs",
    "DelayMarginResult",
    "MarginCriteria",
    "delay_margin",
]
