"""Controllers: the ``Controller`` protocol, NN-MPC variants, PID, and the open-loop constant."""

from flexmpc.control.constant import ConstantController
from flexmpc.control.nnmpc import NNMPC, NNMPCConfig, gd_step_size, terminal_constraint_horizon
from flexmpc.control.pid import PIDConfig, PIDController
from flexmpc.control.protocol import STATUS_OK, Controller, ControllerInfo
from flexmpc.narx import NarxWeights

__all__ = [
    "Controller",
    "ControllerInfo",
    "ConstantController",
    "STATUS_OK",
    "NarxWeights",
    "NNMPC",
    "NNMPCConfig",
    "PIDConfig",
    "PIDController",
    "gd_step_size",
    "terminal_constraint_horizon",
]
