"""The ``Controller`` protocol and the diagnostics record every controller fills each step."""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Controller",
    "ControllerInfo",
    "STATUS_OK",
    "STATUS_SATURATED",
    "STATUS_EXTRAPOLATING",
    "STATUS_NONFINITE",
]

STATUS_OK = "ok"
#: A command sits at its limit (the actuators cannot deliver more): never ``ok``.
STATUS_SATURATED = "saturated"
#: The model was used outside its identification box.
STATUS_EXTRAPOLATING = "extrapolating"
#: The solver produced a non-finite cost or plan (the last command is held).
STATUS_NONFINITE = "nonfinite"


class _InfoFields(NamedTuple):
    cost: float
    iterations: int
    prediction_N: np.ndarray
    output_bias: np.ndarray
    solve_time_s: float
    status: str
    extra: dict


class ControllerInfo(_InfoFields):
    """Diagnostics of one controller step (immutable: a named tuple, so a controller makes
    one per period for about the cost of a tuple).

    Attributes
    ----------
    cost : float
        Cost reached by the optimiser (nan where there is none, e.g. PID).
    iterations : int
        Optimiser iterations used.
    prediction_N : ndarray, shape (2,)
        The model's one-step prediction of the next measurement, N (nan if no model).
    output_bias : ndarray, shape (2,)
        The output-layer bias ``b2`` in use (scaled units), or zeros.
    solve_time_s : float
        Wall time of the step, s.
    status : str
        ``"ok"`` or a short reason: ``"saturated"`` (a command at its limit),
        ``"extrapolating"`` (the model used outside its box), ``"nonfinite"``, ...
    extra : dict
        Variant-specific figures (e.g. the terminal-constraint residual).

    Notes
    -----
    Every field has a default (each instance its own arrays and dict).
    ``ControllerInfo._make((cost, iterations, prediction_N, output_bias, solve_time_s, status,
    extra))`` builds one from all seven without the defaults' work, for a controller's step.
    """

    __slots__ = ()

    def __new__(cls, cost: float = float("nan"), iterations: int = 0,
                prediction_N: np.ndarray | None = None, output_bias: np.ndarray | None = None,
                solve_time_s: float = 0.0, status: str = STATUS_OK,
                extra: dict | None = None) -> ControllerInfo:
        return tuple.__new__(cls, (
            cost, iterations, np.full(2, np.nan) if prediction_N is None else prediction_N,
            np.zeros(2) if output_bias is None else output_bias, solve_time_s, status,
            {} if extra is None else extra))


@runtime_checkable
class Controller(Protocol):
    """A two-input, two-output force controller.

    Timing convention (``docs/control.md``): ``step(y(k), r)`` returns ``u(k)``, applied by the plant
    over the period ``[k, k+1)``; the next measurement ``y(k+1)`` is the load cells' mean over it.

    Attributes
    ----------
    preview_steps : int
        How many future reference samples ``step`` wants (the MPC's P; 1 for PID).
    last_info : ControllerInfo
        Diagnostics of the last step.
    """

    preview_steps: int
    last_info: ControllerInfo

    def reset(self, y_past: np.ndarray, u_past: np.ndarray) -> None:
        """Start from past measurements (shape (h, 2), N) and commands (shape (h, 2), V), oldest
        first, most recent last."""
        ...

    def step(self, y_measured: np.ndarray, reference_future: np.ndarray) -> np.ndarray:
        """One control period: measurement (2,) N and reference preview (preview_steps, 2) N to
        the command (2,) V."""
        ...
