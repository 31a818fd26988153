"""The best scheduling the OS grants a real-time loop, without failing where it grants none.

:func:`best_scheduling` tries, in order, and keeps what works: a CPU of its own (affinity, where
the machine has more than one), the ``SCHED_FIFO`` real-time policy (needs ``CAP_SYS_NICE`` or
root), else a higher priority (a negative nice value, the same rights), and reports what it got;
:func:`gc_out_of_the_period` keeps Python's garbage collector from running inside a period.
"""

from __future__ import annotations

import contextlib
import gc
import os
from collections.abc import Iterator

__all__ = ["best_scheduling", "gc_out_of_the_period", "scheduled"]


def best_scheduling(cpu: int | None = None, *, fifo_priority: int = 10) -> dict:
    """Ask the OS for the best scheduling it grants this process; what was granted.

    Parameters
    ----------
    cpu : int, optional
        Pin the process to this CPU (``None``: leave the affinity as it is).
    fifo_priority : int
        Priority of the ``SCHED_FIFO`` policy (1-99).

    Returns
    -------
    dict
        ``cpu`` (the pinned CPU or ``None``), ``policy`` (``"SCHED_FIFO"``, ``"nice N"`` or
        ``"default"``), ``notes`` (what was refused, and why).
    """
    got: dict = {"cpu": None, "policy": "default", "notes": []}
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        try:
            n = len(os.sched_getaffinity(0))
            if n > 1:
                os.sched_setaffinity(0, {int(cpu) % (os.cpu_count() or 1)})
                got["cpu"] = int(cpu) % (os.cpu_count() or 1)
            else:
                got["notes"].append("one CPU only: not pinned")
        except OSError as exc:
            got["notes"].append(f"affinity refused: {exc}")
    tids = _threads()
    if hasattr(os, "sched_setscheduler"):
        try:
            for tid in tids:  # every thread: the loop waits on the OPC UA client's thread
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(fifo_priority))
            got["policy"] = "SCHED_FIFO"
            return got
        except (OSError, AttributeError) as exc:
            got["notes"].append(f"SCHED_FIFO refused: {exc}")
    try:
        for tid in tids:
            os.setpriority(os.PRIO_PROCESS, tid, -5)
        got["policy"] = "nice -5"
    except (OSError, AttributeError) as exc:
        got["notes"].append(f"negative nice refused: {exc}")
    return got


@contextlib.contextmanager
def scheduled(cpu: int | None = None) -> Iterator[dict]:
    """:func:`best_scheduling` for the duration of the ``with`` block; on exit every thread of
    the process (those started inside included) gets back the policy, priority and affinity the
    process had before, so a library caller (a test, a notebook) is not left real-time."""
    before_aff = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    try:
        before_pol = os.sched_getscheduler(0), os.sched_getparam(0)
    except (OSError, AttributeError):
        before_pol = None
    try:
        before_nice = os.getpriority(os.PRIO_PROCESS, 0)
    except (OSError, AttributeError):
        before_nice = None
    try:
        yield best_scheduling(cpu)
    finally:
        for tid in _threads():
            try:
                if before_pol is not None:
                    os.sched_setscheduler(tid, before_pol[0], before_pol[1])
                if before_nice is not None:
                    os.setpriority(os.PRIO_PROCESS, tid, before_nice)
            except OSError:
                pass
        if before_aff is not None:
            try:
                os.sched_setaffinity(0, before_aff)
            except OSError:
                pass


def _threads() -> list[int]:
    """The ids of this process's threads (Linux), or ``[0]`` (the calling thread)."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


@contextlib.contextmanager
def gc_out_of_the_period() -> Iterator[callable]:
    """While inside, the automatic collector is off and what exists is frozen; the caller runs
    the yielded ``collect()`` (a young-generation pass) in the slack after a period's write."""
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield lambda: gc.collect(0)
    finally:
        gc.unfreeze()
        if was:
            gc.enable()
