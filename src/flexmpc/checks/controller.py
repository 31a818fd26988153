"""``check_controller``: what every ``Controller`` must do."""

from __future__ import annotations

import numpy as np

from flexmpc.checks._require import ConformanceError, require
from flexmpc.control.protocol import ControllerInfo
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin

__all__ = ["check_controller"]


def check_controller(controller, *, plant=None, n_steps: int = 40, seed: int = 0,
                     level_N: float = 12.5) -> None:
    """Check that ``controller`` honours the ``Controller`` protocol.

    Checks: ``preview_steps`` and ``last_info``; closed-loop commands on ``plant`` are finite,
    of shape (2,), inside the plant's limits, with a :class:`ControllerInfo` after each step;
    replaying the same measurements after ``reset`` gives the same commands; a NaN, infinite or
    wrongly shaped measurement, and a too-short reference preview, are refused with
    :class:`~flexmpc.errors.InputError` and leave the state unchanged (the following commands
    equal those of a controller that never saw the bad input).

    Parameters
    ----------
    controller : Controller
    plant : Plant, optional
        Default: the nominal twin.
    n_steps : int
        Steps per trial.
    seed : int
    level_N : float
        Constant reference of the trials, N (both ends).

    Raises
    ------
    ConformanceError
        (an ``AssertionError``, raised explicitly: ``python -O`` checks as much)
        Naming the first property that does not hold.
    """
    if plant is None:
        plant = FlexurePrinterTwin(seed=seed)
    for attr in ("preview_steps", "last_info", "reset", "step"):
        require(hasattr(controller, attr), f"controller has no attribute {attr!r}")
    p = int(controller.preview_steps)
    require(p >= 1, f"preview_steps must be >= 1, got {controller.preview_steps}")
    lim = np.asarray(plant.input_limits_V, dtype=float)
    ref = np.full((p, 2), float(level_N))
    y0 = np.asarray(plant.reset(seed=seed), dtype=float)
    u0 = np.asarray(getattr(plant, "initial_command_V", lim.mean(axis=1)), dtype=float)
    hist_y, hist_u = np.tile(y0, (4, 1)), np.tile(u0, (4, 1))

    # closed loop, recording the measurements
    controller.reset(hist_y, hist_u)
    require(isinstance(controller.last_info, ControllerInfo), "last_info must be a ControllerInfo")
    ys, us = [], []
    y = y0
    for k in range(n_steps):
        u = np.asarray(controller.step(y, ref), dtype=float)
        require(u.shape == (2,), f"step {k}: command must have shape (2,), got {u.shape}")
        require(np.all(np.isfinite(u)), f"step {k}: non-finite command {u}")
        require(np.all(u >= lim[:, 0] - 1e-9) and np.all(u <= lim[:, 1] + 1e-9),
                f"step {k}: command {u} outside the plant's limits {lim.tolist()}")
        info = controller.last_info
        require(isinstance(info, ControllerInfo), f"step {k}: last_info must be a ControllerInfo")
        require(info.solve_time_s >= 0.0, f"step {k}: negative solve_time_s")
        require(isinstance(info.status, str) and info.status, f"step {k}: status must be a string")
        require(np.shape(info.prediction_N) == (2,), f"step {k}: prediction_N must be shape (2,)")
        require(np.shape(info.output_bias) == (2,), f"step {k}: output_bias must be shape (2,)")
        ys.append(y)
        us.append(u)
        y = np.asarray(plant.step(u), dtype=float)

    # replay: same measurements after reset give the same commands
    controller.reset(hist_y, hist_u)
    replay = np.array([controller.step(yk, ref) for yk in ys])
    require(np.array_equal(replay, np.array(us)), "reset did not restore the controller's state")

    # bad inputs are refused and change nothing
    bad_measurements = (
        np.array([np.nan, 12.0]), np.array([12.0, np.inf]), np.zeros(3), np.zeros((2, 1)),
        np.array(12.0),
    )
    bad_references = (np.full((p, 2), np.nan), np.zeros((p, 3)), np.zeros(2))
    controller.reset(hist_y, hist_u)
    half = n_steps // 2
    for yk in ys[:half]:
        controller.step(yk, ref)
    for bad in bad_measurements:
        try:
            controller.step(bad, ref)
        except InputError:
            pass
        else:
            raise ConformanceError(f"step({bad!r}, ...) must raise InputError")
    for bad in bad_references:
        try:
            controller.step(ys[half], bad)
        except InputError:
            pass
        else:
            raise ConformanceError(f"a reference preview of shape {bad.shape} must raise InputError")
    rest = np.array([controller.step(yk, ref) for yk in ys[half:]])
    require(np.array_equal(rest, np.array(us[half:])), "a refused input changed the state")
