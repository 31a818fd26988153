"""Controller tuning by closed-loop runs on a plant (above :mod:`flexmpc.sim`, which it uses)."""

from flexmpc.tuning.pid import PIDTuning, StepModel, simc_config, step_test, tune_pid

__all__ = ["PIDTuning", "StepModel", "simc_config", "step_test", "tune_pid"]
