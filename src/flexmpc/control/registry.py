"""Named controllers: what ``flexmpc simulate --controller NAME`` and ``flexmpc compare`` build.

Every default below was chosen by measurement on the nominal twin; ``docs/control.md`` has the
numbers and the commands that measured them.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from flexmpc.control.constant import ConstantController
from flexmpc.control.nnmpc import NNMPC, NNMPCConfig
from flexmpc.control.pid import PIDConfig, PIDController
from flexmpc.control.specs import (
    C_EXPORTABLE,
    CONTROLLER_NAMES,
    CONTROLLER_SPECS,
    MARGIN_ROW,
    MODEL_CONTROLLERS,
    ONNX_EXPORTABLE,
    PID_CONTROLLERS,
    ROW_SPECS,
    TABLE4_CONTROLLERS,
    ControllerSpec,
    controller_spec,
    row_colour,
    row_label,
)
from flexmpc.errors import InputError

__all__ = [
    "ControllerSpec",
    "CONTROLLER_SPECS",
    "ROW_SPECS",
    "MARGIN_ROW",
    "CONTROLLER_NAMES",
    "MODEL_CONTROLLERS",
    "PID_CONTROLLERS",
    "TABLE4_CONTROLLERS",
    "C_EXPORTABLE",
    "ONNX_EXPORTABLE",
    "controller_spec",
    "row_label",
    "row_colour",
    "make_controller",
    "check_request",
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

#: The delay margin of ``adaptive``: the plan is also scored (weight 0.5) as if every command
#: reached the plant one period late, and moves weigh 0.3 instead of the paper's 0.1, so the
#: loop stays stable and settled with one period more loop delay than it was designed for (the
#: requirement of every default controller); the disturbance gain 0.5 (instead of 0.3) gives
#: back the recovery speed the slower plan costs (after 20 s saturated at 40 N, within 0.03 N
#: of 12 N 1 s after the return).  Chosen over (move weight, late weight, gain) on the
#: nominal, calibrated and two highest-gain machines: the smallest step RMSE at the design
#: delay among the settings that keep a margin of one period on all four (``docs/control.md``,
#: "Delay margin").
DELAY_MARGIN = {"move_weight": 0.3, "late_weight": 0.5, "bias_gain": 0.5}

#: The default of ``adaptive``: the adaptation of ``adaptive-gd``, the cost (a sum of squares)
#: minimised by Gauss-Newton, which reaches the converged optimum in a few iterations where
#: gradient descent stops short of it after 100, over the design delay and one period later
#: (:data:`DELAY_MARGIN`).
ADAPTIVE = replace(ADAPTIVE_GD, **GAUSS_NEWTON, **DELAY_MARGIN)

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
    "adaptive-terminal": replace(ADAPTIVE_GD, terminal=True, **LINE_SEARCH),
    "full-update": NNMPCConfig(bias_gain=0.0, online_rate=0.05, iterations=100),
    # the box is set per model from its identification residuals (robust_box_N); 0.3 N only
    # for a model without recorded metrics
    "robust": NNMPCConfig(bias_gain=0.0, robust_bias_N=0.3, iterations=100),
}

#: The shipped gains of ``pid``, ``pid-ff`` and ``pid-2dof``: ``flexmpc tune-pid`` runs on the
#: nominal twin (the file records the commands, the objective and the scores).
PID_GAINS_FILE = Path(__file__).resolve().parent.parent / "data" / "pid_gains.json"


def _shipped_gains(name: str) -> PIDConfig:
    doc = json.loads(PID_GAINS_FILE.read_text())
    return PIDConfig.from_mapping(doc["controllers"][name]["gains"])


#: ``pid``: per-end PID, every gain tuned in closed loop (``flexmpc.tuning.pid_tuner``).
PID_DEFAULT = _shipped_gains("pid")
#: ``pid-ff``: the two-degree-of-freedom PID (feedback on r(k), the next reference through the
#: inverse of the measured static gain matrix), tuned the same way.
PID_FF_DEFAULT = _shipped_gains("pid-ff")
#: ``pid-2dof``: set-point weighting, and the reference the loop's delay and dominant lag make
#: act now, ``r(k + L)`` of the MPC's preview, fed forward through the inverse of the static
#: gain at the operating point (:class:`~flexmpc.control.pid.PIDConfig`); every gain, the
#: set-point weights and the lag tuned to the objective of ``pid`` and ``pid-ff`` under the same
#: requirements.
PID_2DOF_DEFAULT = _shipped_gains("pid-2dof")
_PID_DEFAULTS: dict[str, PIDConfig] = {"pid": PID_DEFAULT, "pid-ff": PID_FF_DEFAULT,
                                       "pid-2dof": PID_2DOF_DEFAULT}

def paper_cost_overrides(name: str) -> dict[str, Any]:
    """The settings that give controller ``name`` the paper's cost (4) and the adaptation of
    ``adaptive-gd`` (``adaptive``'s :data:`DELAY_MARGIN` undone; ``{}`` for the others, which
    have them already): what the paper's sweeps of its proposed controller (Tables II, III)
    run."""
    if name == "adaptive":
        return {k: getattr(ADAPTIVE_GD, k) for k in DELAY_MARGIN}
    return {}


def robust_box_N(model: Any) -> float | None:
    """The robust MPC's output-bias box from the identification residuals: the model's
    multi-step test RMSE (mean of the two outputs, N; the horizon of the test is the MPC's
    P = 7), or ``None`` for a model without recorded metrics."""
    metrics = (getattr(model, "metadata_", None) or {}).get("metrics", {})
    value = metrics.get("multi_step_rmse_N", {}).get("mean")
    if value is None or not (float(value) > 0.0):
        return None
    return float(value)


def default_config(name: str) -> NNMPCConfig | PIDConfig:
    """The default settings of the controller called ``name`` (not ``constant``)."""
    if name in _NNMPC_DEFAULTS:
        return _NNMPC_DEFAULTS[name]
    if name in _PID_DEFAULTS:
        return _PID_DEFAULTS[name]
    raise InputError(f"controller {name!r} has no config; one of {', '.join(CONTROLLER_NAMES)}")


def _limits_pairs(value: Any, name: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """``value`` as two (low, high) pairs of finite voltages with low < high, else InputError."""
    try:
        lim = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        lim = None
    if (lim is None or lim.shape != (2, 2) or not np.all(np.isfinite(lim))
            or np.any(lim[:, 0] >= lim[:, 1])):
        raise InputError(
            f"{name} must be two pairs [[inner_min, inner_max], [outer_min, outer_max]] of "
            f"finite voltages with min < max, V; got {value!r}", param=name
        )
    return tuple(tuple(float(v) for v in row) for row in lim)  # type: ignore[return-value]


def model_loop_delay(model: Any) -> int | None:
    """The loop delay a model was identified at (its ``metadata_["loop_delay_periods"]``),
    periods; ``None`` where it does not say."""
    meta = getattr(model, "metadata_", None)
    d = meta.get("loop_delay_periods") if isinstance(meta, dict) else None
    return None if d is None else int(d)


def check_model_delay(model_delay_periods: int | None, loop_delay_periods: int | None) -> None:
    """Refuse a model identified at another loop delay than the loop it is to control.

    Raises
    ------
    InputError
        Naming both delays (``None`` on either side: not checked).
    """
    if model_delay_periods is None or loop_delay_periods is None:
        return
    if int(model_delay_periods) != int(loop_delay_periods):
        raise InputError(
            f"the model was identified at a loop delay of {int(model_delay_periods)} "
            f"period(s), but the loop has {int(loop_delay_periods)}: identify it on this loop "
            "(the same --plant, or identify --machine)", param="model")


def check_request(name: str, *, model: Any = None, u_V: Any = None,
                  loop_delay_periods: int | None = None) -> None:
    """Refuse, without building it, a controller :func:`make_controller` would refuse for its
    name, its model, its command and the loop's delay (a run checks before it connects and
    builds the controller once, connected).

    Raises
    ------
    InputError
        Naming the argument: ``controller`` unknown, ``u_V`` missing for ``constant``, ``model``
        missing for a model-based controller or identified at another loop delay.
    """
    spec = controller_spec(name)
    if name == "constant" and u_V is None:
        raise InputError("controller 'constant' needs u_V, the command (inner, outer), V",
                         param="u_V")
    if spec.needs_model:
        if model is None:
            raise InputError(f"controller {name!r} needs model, an identified network (.npz file)",
                             param="model")
        check_model_delay(model_loop_delay(model), loop_delay_periods)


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
        than the model's sample period, and a ``loop_delay_periods`` (the loop's delay,
        periods) other than the one the model was identified at (its file's
        ``loop_delay_periods``; not checked for older files).

    Returns
    -------
    Controller
        Call ``reset(y_past, u_past)`` then ``step(y, r_future)`` each period (as
        :func:`~flexmpc.sim.simulate_closed_loop` does).
    """
    check_request(name, model=model, u_V=options.get("u_V"),
                  loop_delay_periods=options.get("loop_delay_periods"))
    config = dict(config or {})
    limits = options.get("input_limits_V")
    if limits is not None:
        limits = _limits_pairs(limits, "input_limits_V")
    if "input_limits_V" in config:
        config["input_limits_V"] = _limits_pairs(config["input_limits_V"], "input_limits_V")
    if name == "constant":
        if config:
            raise InputError("controller 'constant' takes no config settings", param="config")
        return ConstantController(options["u_V"])
    if name in _PID_DEFAULTS:
        base = _PID_DEFAULTS[name]
        if limits is not None:
            base = replace(base, input_limits_V=limits)
        if options.get("control_period_s") is not None:
            base = replace(base, control_period_s=float(options["control_period_s"]))
        return PIDController(PIDConfig.from_mapping(config, base), name=name)
    if name in _NNMPC_DEFAULTS:
        base = _NNMPC_DEFAULTS[name]
        if limits is not None:
            base = replace(base, input_limits_V=limits)
        if name == "robust" and "robust_bias_N" not in config:
            box = robust_box_N(model)
            if box is not None:
                base = replace(base, robust_bias_N=box)
        period = options.get("control_period_s")
        return NNMPC(model, NNMPCConfig.from_mapping(config, base), name=name,
                     control_period_s=None if period is None else float(period))
    raise InputError(f"controller {name!r} is not one of {', '.join(CONTROLLER_NAMES)}",
                     param="controller")
