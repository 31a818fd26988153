"""Reproducible PID tuning on a plant: an open-loop step test, SIMC rules, and a search of the
one SIMC parameter (the closed-loop time constant) on the step, ramp and sine references."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flexmpc._paper import TABLE4_REFERENCES
from flexmpc.control.pid import PIDConfig, PIDController
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import make_reference, simulate_closed_loop
from flexmpc.sim.metrics import rmse_N

__all__ = ["StepModel", "PIDTuning", "step_test", "simc_config", "tune_pid"]

#: Closed-loop time constants searched, s.
TAU_C_GRID_S = (0.0, 0.0025, 0.005, 0.01, 0.015, 0.02, 0.03, 0.05)


@dataclass(frozen=True)
class StepModel:
    """First order plus dead time per end, from :func:`step_test`.

    Attributes
    ----------
    gain_N_per_V : ndarray, shape (2,)
        Static gain of each end's force to its own command.
    time_constant_s : ndarray, shape (2,)
        Time to 63 % of the change, less the dead time.
    dead_time_s : ndarray, shape (2,)
        One control period (a command acts on the next measurement) plus half a period.
    """
    gain_N_per_V: np.ndarray
    time_constant_s: np.ndarray
    dead_time_s: np.ndarray


@dataclass(frozen=True)
class PIDTuning:
    """Outcome of :func:`tune_pid`: the config, the step model, and the search table."""
    config: PIDConfig
    model: StepModel
    tau_c_s: float
    table: dict  # tau_c_s -> {reference: mean RMSE N}


def step_test(plant: Any, *, du_V: float = 0.2, hold_s: float = 1.0, repeats: int = 4,
              seed: int = 0) -> StepModel:
    """Open-loop steps of ``du_V`` on each command in turn, averaged over ``repeats``.

    Parameters
    ----------
    plant : Plant
        Started at its ``initial_command_V`` (or the middle of its limits).
    du_V : float
        Step size, V.
    hold_s : float
        Time held before and after each step, s.
    repeats : int
        Up-and-down steps averaged against the measurement noise.
    seed : int
    """
    if not (np.isfinite(du_V) and du_V > 0):
        raise InputError(f"du_V must be a positive voltage, got {du_V!r}")
    dt = float(plant.control_period_s)
    n = int(round(hold_s / dt))
    u0 = np.asarray(getattr(plant, "initial_command_V", np.mean(plant.input_limits_V, axis=1)))
    gains, taus = np.zeros(2), np.zeros(2)
    for ch in range(2):
        resp = np.zeros(n)
        plant.reset(seed=seed)
        for _ in range(n):
            plant.step(u0)
        for _ in range(repeats):
            base = np.mean([plant.step(u0)[ch] for _ in range(n // 2)])
            u = u0.copy()
            u[ch] += du_V
            ys = np.array([plant.step(u)[ch] for _ in range(n)])
            resp += (ys - base) / repeats
            for _ in range(n // 2):
                plant.step(u0)
        final = np.mean(resp[n // 2 :])
        gains[ch] = final / du_V
        k63 = int(np.argmax(resp >= 0.63 * final))
        taus[ch] = max(0.0, k63 * dt)
    dead = np.full(2, 1.5 * dt)
    return StepModel(gain_N_per_V=gains, time_constant_s=np.maximum(taus - dt, 0.0),
                     dead_time_s=dead)


def simc_config(model: StepModel, tau_c_s: float, base: PIDConfig | None = None) -> PIDConfig:
    """SIMC PI rules (Skogestad 2003): ``kc = tau / (K (tau_c + theta))``,
    ``tau_i = min(tau, 4 (tau_c + theta))``; a vanishing ``tau`` gives the pure integral
    controller ``ki = 1 / (K (tau_c + theta))``."""
    k, tau, theta = model.gain_N_per_V, model.time_constant_s, model.dead_time_s
    ki = 1.0 / (k * (tau_c_s + theta))
    tau_i = np.minimum(tau, 4.0 * (tau_c_s + theta))
    kp = ki * tau_i
    return replace(base or PIDConfig(), kp_V_per_N=tuple(kp), ki_V_per_N_s=tuple(ki),
                   kd_V_s_per_N=(0.0, 0.0))


def tune_pid(make_plant: Any = None, *, seed: int = 0, tau_c_grid_s=TAU_C_GRID_S,
             base: PIDConfig | None = None, settle_s: float = 1.0) -> PIDTuning:
    """Tune the PID on a plant: :func:`step_test`, then the SIMC closed-loop time constant with
    the lowest mean RMSE over the step, ramp and sine references (same seed for all).

    Parameters
    ----------
    make_plant : callable, optional
        ``make_plant() -> Plant`` (default: the nominal twin).
    seed : int
    tau_c_grid_s : sequence of float
    base : PIDConfig, optional
        Limits and filter times kept.
    settle_s : float
        Closed-loop settling on the reference's first value before each record (as in the
        controller comparison).
    """
    if make_plant is None:

        def make_plant():
            return FlexurePrinterTwin(seed=seed)

    model = step_test(make_plant(), seed=seed)
    table: dict = {}
    best, best_tc = np.inf, None
    for tc in tau_c_grid_s:
        cfg = simc_config(model, tc, base)
        row = {}
        for ref in TABLE4_REFERENCES:
            res = simulate_closed_loop(make_plant(), PIDController(cfg), make_reference(ref),
                                       seed=seed, settle_s=settle_s)
            row[ref] = float(np.mean(rmse_N(res))) if np.all(np.isfinite(res.y_N)) else np.inf
        table[float(tc)] = row
        score = float(np.mean(list(row.values())))
        if score < best:
            best, best_tc = score, tc
    return PIDTuning(simc_config(model, best_tc, base), model, float(best_tc), table)
