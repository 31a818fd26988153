"""Named controllers: what ``flexmpc simulate --controller NAME`` and ``flexmpc compare`` build.

Every default below was chosen by measurement on the nominal twin; ``docs/control.md`` has the
numbers and the commands that measured them.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from flexmpc.control.constant import ConstantController
from flexmpc.control.nnmpc import NNMPC, NNMPCConfig
from flexmpc.control.pid import PIDConfig, PIDController
from flexmpc.errors import InputError

__all__ = [
    "CONTROLLER_NAMES",
    "MODEL_CONTROLLERS",
    "TABLE4_CONTROLLERS",
    "make_controller",
    "default_config",
]

#: Algorithm 1's update of the one-step prediction error, fed into an input-disturbance
#: estimate (gain 0.3) instead of the output bias with gain 1; the commands the network sees
#: kept within its identification box widened by 0.25 (scaled units); cost (4) minimised by the
#: paper's gradient descent (5)-(6), N = 100, eta per model: the controller ``adaptive-gd``.
ADAPTIVE_GD = NNMPCConfig(bias_gain=0.3, disturbance_model="input", model_input_margin=0.25,
                          iterations=100)

#: Gauss-Newton settings: at most 10 projected Levenberg-Marquardt iterations, stopping once no
#: scaled input moves more than 1e-6 (3 iterations on average in closed loop on the twin).
GAUSS_NEWTON = {"solver": "gn", "iterations": 10, "tolerance": 1e-6}

#: The default of ``adaptive``: the same cost and adaptation as ``adaptive-gd``, the cost (a
#: sum of squares) minimised by Gauss-Newton, which reaches the converged optimum in a few
#: iterations where gradient descent stops short of it after 100.
ADAPTIVE = replace(ADAPTIVE_GD, **GAUSS_NEWTON)

#: The standard (static-model) NN-MPC with the paper's gradient descent: ``nnmpc``.
STANDARD = NNMPCConfig(bias_gain=0.0, iterations=100)

#: The paper's gradient descent with a step stable for the local curvature: each of the N = 100
#: steps backtracked from eta by Armijo's rule (a fixed eta diverges where the cost's curvature
#: exceeds 2 / eta, as it does on a mismatched plant): ``adaptive-gd`` and ``adaptive-paper``.
LINE_SEARCH = {"line_search": True}

_NNMPC_DEFAULTS: dict[str, NNMPCConfig] = {
    "nnmpc": STANDARD,
    "nnmpc-gn": replace(STANDARD, **GAUSS_NEWTON),
    "adaptive": ADAPTIVE,
    "adaptive-gd": replace(ADAPTIVE_GD, **LINE_SEARCH),
    "adaptive-paper": NNMPCConfig(bias_gain=1.0, iterations=100, **LINE_SEARCH),
    "adaptive-terminal": replace(ADAPTIVE_GD, terminal=True),
    "full-update": NNMPCConfig(bias_gain=0.0, online_rate=0.05, iterations=100),
    "robust": NNMPCConfig(bias_gain=0.0, robust_bias_N=0.3, iterations=100),
}

#: PID gains from ``flexmpc.control.pid_tuning.tune_pid()`` on the nominal twin, seed 0
#: (SIMC with tau_c = 10 ms on a 4.30 / 4.45 N/V step model: an integral controller).
PID_DEFAULT = PIDConfig(kp_V_per_N=(0.0, 0.0), ki_V_per_N_s=(9.29, 8.99),
                        kd_V_s_per_N=(0.0, 0.0))

CONTROLLER_NAMES: tuple[str, ...] = (*_NNMPC_DEFAULTS, "pid", "constant")
#: Controllers that need an identified model.
MODEL_CONTROLLERS: tuple[str, ...] = tuple(_NNMPC_DEFAULTS)
#: The rows of Table IV in ``flexmpc compare``: gradient descent against Gauss-Newton for the
#: standard (``nnmpc`` / ``nnmpc-gn``) and the adaptive (``adaptive-gd`` / ``adaptive``) NN-MPC.
TABLE4_CONTROLLERS: tuple[str, ...] = (
    "pid", "nnmpc", "nnmpc-gn", "robust", "adaptive", "adaptive-gd", "adaptive-paper",
    "adaptive-terminal", "full-update",
)


def default_config(name: str) -> NNMPCConfig | PIDConfig:
    """The default settings of the controller called ``name`` (not ``constant``)."""
    if name in _NNMPC_DEFAULTS:
        return _NNMPC_DEFAULTS[name]
    if name == "pid":
        return PID_DEFAULT
    raise InputError(f"controller {name!r} has no config; one of {', '.join(CONTROLLER_NAMES)}")


def make_controller(name: str, *, model: Any = None, config: dict | None = None, **options: Any):
    """Build the controller called ``name``.

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    model : NarxNet or NarxWeights, optional
        The identified model (needed by the model-based controllers).
    config : dict, optional
        Settings overriding the defaults (``--config C.toml``, its ``[controller]`` table); keys
        are the fields of :class:`~flexmpc.control.nnmpc.NNMPCConfig` or
        :class:`~flexmpc.control.pid.PIDConfig`.
    **options
        ``u_V`` for ``constant``; ``input_limits_V`` (the plant's) and ``control_period_s`` (the
        loop's, s) for the others; a model-based controller refuses a ``control_period_s`` other
        than the model's sample period.
    """
    config = dict(config or {})
    limits = options.get("input_limits_V")
    if limits is not None:
        limits = tuple(map(tuple, [[float(v) for v in row] for row in limits]))
    if name == "constant":
        u_V = options.get("u_V")
        if u_V is None:
            raise InputError("--controller constant needs --u-V INNER OUTER")
        if config:
            raise InputError("--controller constant takes no --config settings")
        return ConstantController(u_V)
    if name == "pid":
        base = PID_DEFAULT
        if limits is not None:
            base = replace(base, input_limits_V=limits)
        if options.get("control_period_s") is not None:
            base = replace(base, control_period_s=float(options["control_period_s"]))
        return PIDController(PIDConfig.from_mapping(config, base), name=name)
    if name in _NNMPC_DEFAULTS:
        if model is None:
            raise InputError(f"--controller {name} needs an identified model: pass --model M.npz")
        base = _NNMPC_DEFAULTS[name]
        if limits is not None:
            base = replace(base, input_limits_V=limits)
        if "input_limits_V" in config:
            config["input_limits_V"] = tuple(map(tuple, config["input_limits_V"]))
        period = options.get("control_period_s")
        return NNMPC(model, NNMPCConfig.from_mapping(config, base), name=name,
                     control_period_s=None if period is None else float(period))
    raise InputError(f"--controller {name!r} is not one of {', '.join(CONTROLLER_NAMES)}")
