"""A soak: a long closed loop on the twin in simulated time with random faults.

Used by ``benchmarks/soak.py`` (an hour) and by the test suite (minutes).  The primary controller
is the registry's ``adaptive`` with a model where one is given, else a small PI force controller;
an operator model re-arms one second after each safe stop, so the run keeps exercising the
supervisor.  Reports: commands non-finite (must be 0), limit and rate violations (0), the largest
output bias, the state counts and the resident memory growth.
"""

from __future__ import annotations

import gc
import os
import time
from pathlib import Path

import numpy as np

from flexmpc._limits import DEFAULT_INPUT_LIMITS_V
from flexmpc.control.protocol import ControllerInfo
from flexmpc.control.registry import CONTROLLER_NAMES, make_controller
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime.faults import FaultyController, FaultyMachine, random_faults
from flexmpc.runtime.machine import SimulatedMachine
from flexmpc.runtime.model_file import load_model
from flexmpc.runtime.runner import Runner
from flexmpc.runtime.supervisor import InlineCall, State, Supervisor
from flexmpc.runtime.timing import SimulatedClock
from flexmpc.sim.references import ConstantReference

__all__ = ["PIForceController", "rss_bytes", "run_soak"]


class PIForceController:
    """Decoupled PI force control per end around a command offset (a plain baseline).

    Parameters
    ----------
    u0_V : array_like, shape (2,)
        Command offset, V.
    kp_V_per_N, ki_V_per_N_s : float
        Gains.
    period_s : float
    limits_V : array_like, shape (2, 2)
        Integrator clamp, V.
    """
    preview_steps = 1

    def __init__(self, u0_V, kp_V_per_N=0.02, ki_V_per_N_s=2.0, period_s=0.01,
                 limits_V=DEFAULT_INPUT_LIMITS_V) -> None:
        self.u0 = np.asarray(u0_V, dtype=float)
        self.kp, self.ki, self.dt = float(kp_V_per_N), float(ki_V_per_N_s), float(period_s)
        self.lim = np.asarray(limits_V, dtype=float)
        self.integral = np.zeros(2)
        self.last_info = ControllerInfo()

    def reset(self, y_past: np.ndarray, u_past: np.ndarray) -> None:
        """Bumpless: the integrator starts at the last command."""
        self.integral = np.asarray(u_past, dtype=float)[-1] - self.u0
        self.last_info = ControllerInfo()

    def step(self, y_measured: np.ndarray, reference_future: np.ndarray) -> np.ndarray:
        e = np.asarray(reference_future, dtype=float)[0] - np.asarray(y_measured, dtype=float)
        self.integral = np.clip(
            self.integral + self.ki * self.dt * e, self.lim[:, 0] - self.u0, self.lim[:, 1] - self.u0
        )
        return self.u0 + self.integral + self.kp * e


def rss_bytes() -> int:
    """Resident set size of this process, bytes (Linux; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def run_soak(
    duration_s: float = 3600.0,
    *,
    seed: int = 0,
    fault_rate_per_s: float = 0.02,
    model_path: str | Path | None = None,
    level_N: float = 12.0,
    rearm_after_s: float = 1.0,
) -> dict:
    """Run the soak; return its figures.

    Parameters
    ----------
    duration_s : float
        Simulated time, s.
    seed : int
    fault_rate_per_s : float
        Expected faults per simulated second (all kinds of :mod:`flexmpc.runtime.faults`).
    model_path : path, optional
        Model for the ``adaptive`` controller (PI without it).
    level_N : float
        Constant force reference, N.
    rearm_after_s : float
        The operator model re-arms this long after a safe stop, s.

    Returns
    -------
    dict
        ``periods``, ``wall_s``, ``nonfinite_commands``, ``limit_violations``,
        ``rate_violations``, ``max_abs_output_bias``, ``state_share``, ``faults_injected``,
        ``transitions``, ``rss_growth_MB``, ``controller``, ``rmse_N`` (over periods in RUNNING).
    """
    twin = FlexurePrinterTwin(seed=seed)
    T = twin.control_period_s
    n = int(round(duration_s / T))
    rng = np.random.default_rng(seed)
    faults = random_faults(rng, n, rate_per_period=fault_rate_per_s * T)
    clock = SimulatedClock()
    controller_name = "pi"
    primary = None
    if model_path is not None:
        if "adaptive" in CONTROLLER_NAMES:
            primary = make_controller("adaptive", model=load_model(model_path))
            controller_name = "adaptive"
    if primary is None:
        primary = PIForceController(twin.initial_command_V, period_s=T, limits_V=twin.input_limits_V)
    ctrl = FaultyController(primary, faults, advance=clock.advance)
    fallback = PIForceController(twin.initial_command_V, period_s=T, limits_V=twin.input_limits_V)
    sup = Supervisor(
        ctrl, twin.input_limits_V, T, fallback=fallback, call=InlineCall(clock.now), timer=clock.now
    )
    machine = FaultyMachine(SimulatedMachine(twin, seed=seed), faults)
    limits = twin.input_limits_V
    max_step = sup.max_step_V + 1e-12
    acc = {
        "nonfinite": 0, "limit": 0, "rate": 0, "bias": 0.0, "safe_since": None,
        "last_u": None, "states": {s.value: 0 for s in State}, "e2": np.zeros(2), "n_run": 0,
    }

    class _Watch:
        """Checks every command written, without keeping them."""
        def __init__(self, m):
            self.m = m
            self.control_period_s = m.control_period_s
            self.input_limits_V = m.input_limits_V

        def connect(self):
            u = self.m.connect()
            acc["last_u"] = np.asarray(u, dtype=float)
            return u

        def reconnect(self):
            return self.m.reconnect()

        def read(self):
            return self.m.read()

        def close(self):
            self.m.close()

        def write(self, u):
            if not np.all(np.isfinite(u)):
                acc["nonfinite"] += 1
            if np.any(u < limits[:, 0]) or np.any(u > limits[:, 1]):
                acc["limit"] += 1
            if np.any(np.abs(u - acc["last_u"]) > max_step):
                acc["rate"] += 1
            acc["last_u"] = np.array(u, dtype=float)
            self.m.write(u)

    def operator(runner: Runner, t_s: float) -> None:
        st = runner.supervisor.state
        acc["states"][st.value] += 1
        info = runner.supervisor.last_info
        if info is not None:
            acc["bias"] = max(acc["bias"], float(np.max(np.abs(info.output_bias))))
        if st is State.RUNNING:
            y, _ = machine.machine.read()
            acc["e2"] += (level_N - y) ** 2
            acc["n_run"] += 1
        if st is State.SAFE or st is State.FALLBACK:
            if acc["safe_since"] is None:
                acc["safe_since"] = t_s
            elif t_s - acc["safe_since"] >= rearm_after_s:
                runner.request_arm()
                acc["safe_since"] = None
        else:
            acc["safe_since"] = None

    runner = Runner(
        _Watch(machine), sup, ConstantReference(level_N, duration_s=duration_s), clock=clock,
        keep_trace=False, on_period=operator,
    )
    gc.collect()
    # warm up the compiled twin before the memory baseline
    twin.reset(seed=seed)
    twin.step(twin.initial_command_V)
    rss0 = rss_bytes()
    t0 = time.perf_counter()
    result = runner.run(duration_s)
    wall = time.perf_counter() - t0
    gc.collect()
    rss1 = rss_bytes()
    total = max(1, sum(acc["states"].values()))
    return {
        "controller": controller_name,
        "simulated_s": duration_s,
        "periods": result.summary["periods"] - result.summary["liftoff_periods"],
        "skipped_periods": result.summary["skipped_periods"],
        "missed_deadlines": result.summary["missed_deadlines"],
        "wall_s": wall,
        "us_per_period": wall / max(1, result.summary["periods"]) * 1e6,
        "faults_injected": len(faults),
        "fault_counts": result.summary["fault_counts"],
        "transitions": len(result.transitions),
        "nonfinite_commands": acc["nonfinite"],
        "limit_violations": acc["limit"],
        "rate_violations": acc["rate"],
        "max_abs_output_bias": acc["bias"],
        "state_share": {k: v / total for k, v in acc["states"].items()},
        "rmse_running_N": np.sqrt(acc["e2"] / max(1, acc["n_run"])).tolist(),
        "rss_growth_MB": (rss1 - rss0) / 2**20,
        "final_state": result.summary["final_state"],
    }
