"""Controllers: the ``Controller`` protocol, NN-MPC variants, PID, and the open-loop constant."""

from flexmpc.control.constant import ConstantController
from flexmpc.control.protocol import STATUS_OK, Controller, ControllerInfo

__all__ = ["Controller", "ControllerInfo", "ConstantController", "STATUS_OK"]
