"""Running independent tasks serially or on dask.distributed, with the same results either way.

A :class:`Task` names a module-level function and its keyword arguments, seed included (derived
by :func:`task_seed` from the base seed and the task's key, never from the order the tasks run
in), so a serial run and a run on any number of workers give identical results.

:class:`SweepRunner` is a context manager: with ``workers=1`` and no scheduler it calls the
functions in this process; otherwise it starts a :class:`distributed.LocalCluster` of ``workers``
single-threaded processes bound to the loopback interface (or connects to ``scheduler``), and
shuts it down on exit.
"""

from __future__ import annotations

import hashlib
import logging
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from flexmpc.errors import InputError

__all__ = ["Task", "TaskOutcome", "SweepRunner", "task_seed", "ProgressCallback"]

#: ``progress(label, done, total)`` after each finished task.
ProgressCallback = Callable[[str, int, int], None]


def task_seed(base_seed: int, key: str) -> int:
    """A seed in [0, 2**31) from ``base_seed`` and a task key, independent of execution order.

    Parameters
    ----------
    base_seed : int
        The run's seed.
    key : str
        The task's unique key, e.g. ``"table2/M2_P7/step"``.
    """
    digest = hashlib.sha256(f"{int(base_seed)}:{key}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


@dataclass(frozen=True)
class Task:
    """One unit of a sweep.

    Attributes
    ----------
    key : str
        Unique within a sweep; results are returned by key.
    func : callable
        A module-level function (so that worker processes can import it), called as
        ``func(**kwargs)``; it returns a JSON-ready value.
    kwargs : dict
        Its arguments (picklable), the seed among them.
    cost_s : float
        Rough expected run time, s; a distributed run submits the longest tasks first so that
        the workers finish together (results never depend on it).
    """
    key: str
    func: Callable[..., Any]
    kwargs: dict[str, Any] = field(default_factory=dict)
    cost_s: float = 1.0


@dataclass(frozen=True)
class TaskOutcome:
    """What a task gave: its value, or the error it raised.

    Attributes
    ----------
    key : str
    value : Any
        The function's return value (``None`` on error).
    error : str or None
        ``"ExceptionType: message"`` and the traceback's last lines if the task raised.
    elapsed_s : float
        Wall time of the call in the process that ran it, s.
    """
    key: str
    value: Any
    error: str | None
    elapsed_s: float

    @property
    def ok(self) -> bool:
        """Whether the task finished without raising."""
        return self.error is None


def _call(key: str, func: Callable[..., Any], kwargs: dict[str, Any]) -> TaskOutcome:
    """Run one task, catching its exception so that one failure never loses a whole sweep."""
    t0 = time.perf_counter()
    try:
        value = func(**kwargs)
    except Exception as exc:  # noqa: BLE001 - recorded in the results and reported
        tb = traceback.format_exc(limit=4).strip().splitlines()[-6:]
        return TaskOutcome(key, None, f"{type(exc).__name__}: {exc}\n" + "\n".join(tb),
                           time.perf_counter() - t0)
    return TaskOutcome(key, value, None, time.perf_counter() - t0)


class SweepRunner:
    """Runs lists of :class:`Task` serially, on a local cluster, or on an existing scheduler.

    Parameters
    ----------
    workers : int
        1: serial, in this process.  More: a ``LocalCluster`` of that many single-threaded worker
        processes on 127.0.0.1 (no dashboard).
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``); ``workers`` is then ignored.
    host : str
        Interface the local cluster binds to (loopback by default).
    progress : callable, optional
        ``progress(label, done, total)`` after each task.

    Examples
    --------
    >>> with SweepRunner(workers=1) as runner:                     # doctest: +SKIP
    ...     out = runner.run([Task("a", abs, {"x": -1})], label="demo")
    """
    def __init__(
        self,
        workers: int = 1,
        scheduler: str | None = None,
        *,
        host: str = "127.0.0.1",
        progress: ProgressCallback | None = None,
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 256:
            raise InputError(f"workers must be an integer in [1, 256], got {workers!r}")
        if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
            raise InputError(f"scheduler must be an address such as tcp://127.0.0.1:8786, got {scheduler!r}")
        self.workers = workers
        self.scheduler = scheduler
        self.host = host
        self.progress = progress
        self._cluster: Any = None
        self._client: Any = None

    @property
    def mode(self) -> str:
        """``"serial"``, ``"local-cluster"`` or ``"scheduler"``."""
        if self.scheduler is not None:
            return "scheduler"
        return "serial" if self.workers == 1 else "local-cluster"

    @property
    def n_workers(self) -> int:
        """Workers that run tasks (1 when serial)."""
        if self._client is not None:
            return max(1, len(self._client.scheduler_info().get("workers", {})))
        return 1 if self.mode == "serial" else self.workers

    def __enter__(self) -> SweepRunner:
        if self.mode == "serial":
            return self
        # lazy: distributed is slow to import; only the Dask sweep needs it
        from distributed import (
            Client,
            LocalCluster,
        )

        if self.mode == "scheduler":
            self._client = Client(self.scheduler, set_as_default=False)
        else:
            self._cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                host=self.host,
                dashboard_address=":0",  # a free port: never one another cluster holds
                silence_logs=logging.ERROR,
            )
            self._client = Client(self._cluster, set_as_default=False)
            self._client.wait_for_workers(self.workers, timeout=120)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect, and stop the local cluster if this runner started one."""
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def run(self, tasks: Iterable[Task], *, label: str = "tasks") -> dict[str, TaskOutcome]:
        """Run ``tasks``; return their outcomes by key, in the order given.

        Raises
        ------
        InputError
            If two tasks share a key.
        """
        tasks = list(tasks)
        keys = [t.key for t in tasks]
        if len(set(keys)) != len(keys):
            dup = next(k for k in keys if keys.count(k) > 1)
            raise InputError(f"task keys must be unique; {dup!r} appears twice")
        total = len(tasks)
        done: dict[str, TaskOutcome] = {}
        if total == 0:
            return done
        if self.mode == "serial" or self._client is None:
            if self.mode != "serial":
                raise RuntimeError("SweepRunner.run outside its 'with' block")
            for i, t in enumerate(tasks):
                done[t.key] = _call(t.key, t.func, t.kwargs)
                if self.progress is not None:
                    self.progress(label, i + 1, total)
        else:
            # lazy: distributed is slow to import; only the Dask sweep needs it
            from distributed import as_completed

            order = sorted(tasks, key=lambda t: -t.cost_s)
            futures = [
                self._client.submit(_call, t.key, t.func, t.kwargs, pure=False) for t in order
            ]
            for n, fut in enumerate(as_completed(futures, loop=self._client.loop), start=1):
                outcome: TaskOutcome = fut.result()
                done[outcome.key] = outcome
                if self.progress is not None:
                    self.progress(label, n, total)
        return {k: done[k] for k in keys}
