"""One supervised run against a machine, as ``flexmpc run`` does it (the CLI only parses)."""

from __future__ import annotations

import contextlib
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from flexmpc.control.registry import CONTROLLER_NAMES, make_controller
from flexmpc.errors import InputError
from flexmpc.runtime.machine import Machine
from flexmpc.runtime.realtime import scheduled
from flexmpc.runtime.runlog import RunLogWriter
from flexmpc.runtime.runner import Backoff, Runner, stop_on_signals
from flexmpc.runtime.supervisor import InlineCall, Supervisor, SupervisorConfig, ThreadedCall
from flexmpc.runtime.timing import default_clock
from flexmpc.sim.references import Reference

__all__ = ["make_fallback", "run_session"]

_log = logging.getLogger("flexmpc.runtime")


def make_fallback(name: str | None, model: Any = None, **options: Any):
    """The fallback controller called ``name`` from the registry (``None`` or ``"none"``: none).

    ``options`` go to :func:`~flexmpc.control.registry.make_controller` (the machine's
    ``input_limits_V`` and ``control_period_s``).  Returns ``None`` (with a warning) when the
    registry does not offer it.
    """
    if name is None or name == "none":
        return None

    if name not in CONTROLLER_NAMES:
        _log.warning("fallback %r is not available; a controller fault goes straight to SAFE", name)
        return None
    try:
        return make_controller(name, model=model, **options)
    except InputError as exc:
        _log.warning("fallback %r cannot be built (%s); a controller fault goes to SAFE", name, exc)
        return None


def run_session(
    machine: Machine,
    controller,
    reference: Reference,
    *,
    duration_s: float | None,
    fallback=None,
    config: SupervisorConfig | None = None,
    log_path: str | Path | None = None,
    threaded: bool = True,
    handle_signals: bool = True,
    backoff: Backoff | None = None,
    announce=None,
    settle_s: float = 2.0,
    fit_check=None,
    scheduling: bool = False,
    scheduling_cpu: int | None = None,
    hmi=None,
    design_delay_periods: int | None = None,
    arm_at_start: bool = True,
) -> dict:
    """Connect, run the supervised loop, stop safely; return the summary.

    The loop runs on the wall clock with the best scheduling the OS grants, the controllers
    compiled and stepped before it starts and the garbage collector kept out of the periods; on a
    lock-step machine in simulated time (each write steps the machine).

    Parameters
    ----------
    machine : Machine
    controller : Controller
        The primary controller.
    reference : Reference
    duration_s : float or None
        Run time, s (``None``: until SIGINT/SIGTERM).
    fallback : Controller, optional
    config : SupervisorConfig, optional
    log_path : path ending in ``.parquet``, optional
    threaded : bool
        Run the primary in a worker thread (a late step never delays the command).
    handle_signals : bool
        SIGINT/SIGTERM stop, SIGUSR1 arms (main thread only).
    backoff : Backoff, optional
    announce : callable, optional
        Called with one line when the loop starts (after the signal handlers are in place).
    settle_s : float
        Start of ``rmse_settled_N``, s.
    fit_check : ModelFitCheck, optional
        The model's fit on the first contact, checked before the hand-over.
    scheduling : bool
        Ask the OS for the best scheduling it grants (real-time runs of the command line; see
        :func:`~flexmpc.runtime.realtime.best_scheduling`).
    scheduling_cpu : int, optional
        With ``scheduling``, the CPU to pin the process to.
    hmi : flexmpc.hmi.HmiOptions, optional
        Serve the operator's page (its own process) for this run; its address is announced.
    design_delay_periods : int, optional
        The loop delay the controller was designed for (the model's); a loop whose first
        periods show another delay stops at once (SAFE; the summary's
        ``loop_delay_periods["mismatch"]``).
    arm_at_start : bool
        Arm in the first period (default) or start ``DISARMED`` and wait for an arm (the HMI's
        *Arm*, SIGUSR1).

    Returns
    -------
    dict
        :attr:`RunResult.summary`.
    """
    try:
        machine.connect()
    except BaseException:
        machine.close()
        raise
    # the HMI first: a port in use fails before anything else changes, and its process (and
    # the shared memory's tracker) start with ordinary scheduling, not the loop's
    link = hmi_proc = watchdog = None
    if hmi is not None:
        try:
            link, hmi_proc = hmi.start(machine)
        except BaseException:
            machine.close()
            raise
        if announce is not None:
            announce(_hmi_line(hmi_proc, hmi.token_generated))
        # started now, before the loop's scheduling: its thread and what it spawns stay ordinary
        watchdog = hmi.watchdog(hmi_proc)
    log = None
    try:
        clock = default_clock(machine)
        lock_step = getattr(clock, "simulated", False)
        for ctrl in (controller, fallback):
            warm_up(ctrl, machine, reference)
        call = InlineCall(clock.now) if lock_step else ThreadedCall() if threaded else None
        sup = Supervisor(
            controller, machine.input_limits_V, machine.control_period_s, fallback=fallback,
            config=config, call=call, timer=clock.now if lock_step else None, fit_check=fit_check,
        )
        log = RunLogWriter(log_path) if log_path is not None else None
        runner = Runner(
            machine, sup, reference, clock=clock, log=log, keep_trace=False,
            backoff=backoff, settle_s=settle_s, telemetry=link,
            design_delay_periods=design_delay_periods, arm_at_start=arm_at_start,
        )
    except BaseException:
        machine.close()
        if log is not None:
            with contextlib.suppress(OSError):
                log.close()
        if link is not None:
            watchdog.stop()
            link.close()
            hmi_proc.stop()
            link.unlink()
        raise
    log_failure = ""
    sched = contextlib.ExitStack()  # real-time scheduling for the run only, restored after
    try:
        granted = (sched.enter_context(scheduled(scheduling_cpu)) if scheduling and not lock_step
                   else None)
        wall_start = time.time()  # the run time of the HMI's warnings counts from here
        if handle_signals:
            with stop_on_signals(runner):
                if announce is not None:
                    announce(_start_line(machine))
                result = runner.run(duration_s)
        else:
            if announce is not None:
                announce(_start_line(machine))
            result = runner.run(duration_s)
    finally:
        sched.close()
        if log is not None:
            try:
                log.close()
            except OSError:  # the log failed alone: the run and its JSON go on
                log_failure = log.failure or "it could not be written"
        machine.close()
        if link is not None:
            watchdog.stop()
            link.close()
            hmi_proc.stop()
            link.unlink()
    summary = dict(result.summary)
    if log_failure:
        summary["log_error"] = log_failure
        summary["warnings"] = [*summary.get("warnings", []), {
            "time_s": float(log.failed_at_s if log.failed_at_s is not None
                            else summary.get("duration_s", 0.0)),
            "kind": "run-log",
            "message": f"the run log {str(log_path)!r} failed, the run went on without it: "
                       f"{log_failure}",
        }]
        _log.warning("run log %s failed: %s", log_path, log_failure)
    if watchdog is not None:
        summary["hmi"] = _hmi_record(watchdog, wall_start, hmi_proc)
        summary["warnings"] = list(summary.get("warnings", [])) + summary["hmi"]["warnings"]
    summary["command_limits_V"] = np.asarray(machine.input_limits_V).tolist()
    summary["scheduling"] = granted if granted is not None else {
        "policy": "lock-step (simulated time)" if lock_step else "not asked"}
    return summary


def warm_up(controller, machine: Machine, reference: Reference) -> None:
    """Compile and run one step of ``controller`` before the loop starts (the first step of a
    numba controller compiles; it must not be period 0).  The supervisor resets the controller
    when it arms, so the warm-up leaves nothing behind; a controller that fails here fails the
    same way at arming, where the supervisor handles it."""
    if controller is None:
        return
    try:
        y, _ = machine.read()
        u = np.asarray(machine.initial_command_V, dtype=float)
        T = float(machine.control_period_s)
        h = 4
        controller.reset(np.tile(np.asarray(y, dtype=float), (h, 1)), np.tile(u, (h, 1)))
        p = max(1, int(getattr(controller, "preview_steps", 1)))
        for _ in range(2):
            controller.step(np.asarray(y, dtype=float), reference.preview(0.0, p, T))
    except Exception as exc:  # noqa: BLE001 - reported when the supervisor arms
        _log.warning("controller warm-up failed: %s", exc)


def _hmi_line(proc, token_generated: bool) -> str:
    """The HMI's address: with the token when it was generated here, else without it (the
    operator has it in ``$FLEXMPC_HMI_TOKEN``; it is not printed to a terminal or log)."""
    if token_generated:
        return f"HMI at {proc.url}  (token generated; set $FLEXMPC_HMI_TOKEN to choose one)"
    return f"HMI at {proc.base}  (open it with ?token= and the token of $FLEXMPC_HMI_TOKEN)"


def _hmi_record(watchdog, wall_start: float, proc) -> dict:
    """The run JSON's ``hmi`` entry; its warnings carry the run time (``time_s``, from the
    loop's start) as the supervisor's do, and the wall time."""
    rep = watchdog.report()
    warnings = [{"time_s": round(w["wall_time"] - wall_start, 3), "wall_time": w["wall_time"],
                 "message": w["message"], "source": "hmi"} for w in rep["warnings"]]
    return {"address": proc.base, "restarts": rep["restarts"],
            "warnings": warnings}


def _start_line(machine) -> str:
    return (
        f"running at {1e3 * machine.control_period_s:g} ms; SIGINT/SIGTERM stops safely, "
        "SIGUSR1 arms after a reconnect"
    )
