"""Tuning of the baseline controllers by closed-loop optimisation (above ``control`` and ``sim``
in the layers: it runs closed loops)."""

from flexmpc.tuning.pid_tuner import (
    PIDTuningResult,
    TuningObjective,
    gains_configs,
    load_gains,
    static_gain_matrix,
    tune_pid_gains,
)

__all__ = [
    "TuningObjective",
    "PIDTuningResult",
    "static_gain_matrix",
    "tune_pid_gains",
    "load_gains",
    "gains_configs",
]
