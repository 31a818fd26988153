"""Controllers: the ``Controller`` protocol, NN-MPC variants, PID, and the open-loop constant.

The names below load on first use (:pep:`562`), so that :mod:`flexmpc.control.specs` (what
each controller is, plain data) is read by the CLI's help and the report without loading the
solvers.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Where each public name is defined.
_WHERE: dict[str, str] = {
    "Controller": "flexmpc.control.protocol",
    "ControllerInfo": "flexmpc.control.protocol",
    "STATUS_OK": "flexmpc.control.protocol",
    "ConstantController": "flexmpc.control.constant",
    "NarxWeights": "flexmpc.narx",
    "NNMPC": "flexmpc.control.nnmpc",
    "NNMPCConfig": "flexmpc.control.nnmpc",
    "PIDConfig": "flexmpc.control.pid",
    "PIDController": "flexmpc.control.pid",
    "gd_step_size": "flexmpc.control.nnmpc",
    "terminal_constraint_horizon": "flexmpc.control.nnmpc",
}

__all__ = list(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'flexmpc.control' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
