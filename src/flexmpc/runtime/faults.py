"""Fault injection for commissioning tests and soaks: a faulty sensor, a faulty controller, and a
recorder of every command a machine received.

These wrap a real :class:`~flexmpc.runtime.machine.Machine` or controller and corrupt it on a
schedule, so that the supervisor's reactions can be checked on the twin before a real machine.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flexmpc.control.protocol import ControllerInfo
from flexmpc.errors import InputError
from flexmpc.runtime.machine import MachineWrapper

__all__ = [
    "Fault",
    "MEASUREMENT_FAULTS",
    "CONTROLLER_FAULTS",
    "FaultyMachine",
    "FaultyController",
    "RecordingMachine",
    "random_faults",
]

#: Faults of the reading: ``nan``/``inf`` on ``cell`` 0, 1 or both (``cell=None``), ``frozen``
#: (the reading stops changing), ``out_of_range`` (a value far outside), ``spike`` (a jump of
#: ``magnitude`` N) and ``stale`` (the measurement counter stops).
MEASUREMENT_FAULTS = ("nan", "inf", "frozen", "out_of_range", "spike", "stale")
#: Faults of the controller: ``nan_command``, ``raise`` (an exception) and ``overrun`` (a step
#: that takes ``magnitude`` seconds).
CONTROLLER_FAULTS = ("nan_command", "raise", "overrun")


@dataclass(frozen=True)
class Fault:
    """One fault, active over periods ``[start, start + length)``.

    Attributes
    ----------
    kind : str
        One of :data:`MEASUREMENT_FAULTS` or :data:`CONTROLLER_FAULTS`.
    start : int
        First period (counted in calls to ``read`` or ``step``).
    length : int
        Periods.
    cell : int or None
        0 (inner), 1 (outer) or ``None`` (both), for measurement faults.
    magnitude : float
        Spike height (N), out-of-range value (N) or overrun time (s).
    """

    kind: str
    start: int
    length: int = 1
    cell: int | None = None
    magnitude: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in MEASUREMENT_FAULTS + CONTROLLER_FAULTS:
            raise InputError(
                f"kind must be one of {', '.join(MEASUREMENT_FAULTS + CONTROLLER_FAULTS)}, "
                f"got {self.kind!r}"
            )
        if self.start < 0 or self.length < 1:
            raise InputError(f"start must be >= 0 and length >= 1, got {self.start}, {self.length}")
        if self.cell not in (None, 0, 1):
            raise InputError(f"cell must be 0, 1 or None, got {self.cell!r}")

    def active(self, k: int) -> bool:
        """Whether the fault is on at period ``k``."""
        return self.start <= k < self.start + self.length


def _cells(fault: Fault) -> list[int]:
    return [0, 1] if fault.cell is None else [fault.cell]


class FaultyMachine(MachineWrapper):
    """A machine whose readings are corrupted by a list of measurement :class:`Fault`.

    Parameters
    ----------
    machine : Machine
    faults : sequence of Fault
    """

    def __init__(self, machine, faults=()) -> None:
        super().__init__(machine)
        self.faults = [f for f in faults if f.kind in MEASUREMENT_FAULTS]
        self._k = -1
        self._frozen: np.ndarray | None = None
        self._seq_hold: int | None = None

    def read(self) -> tuple[np.ndarray, int]:
        """The machine's reading with the faults active now applied."""
        y, seq = self.machine.read()
        y = np.array(y, dtype=float)
        self._k += 1
        frozen = stale = False
        for f in self.faults:
            if not f.active(self._k):
                continue
            cells = _cells(f)
            if f.kind == "nan":
                y[cells] = np.nan
            elif f.kind == "inf":
                y[cells] = np.inf
            elif f.kind == "out_of_range":
                y[cells] = f.magnitude or 500.0
            elif f.kind == "spike":
                y[cells] += f.magnitude or 20.0
            elif f.kind == "frozen":
                frozen = True
                if self._frozen is None:
                    self._frozen = y.copy()
                y[cells] = self._frozen[cells]
            elif f.kind == "stale":
                stale = True
                if self._seq_hold is None:
                    self._seq_hold = seq
                seq = self._seq_hold
        if not frozen:
            self._frozen = None
        if not stale:
            self._seq_hold = None
        return y, seq


class FaultyController:
    """A controller that fails on a schedule of controller :class:`Fault`.

    Parameters
    ----------
    controller : Controller
    faults : sequence of Fault
    advance : callable, optional
        Called with the overrun time, s, to let it pass (a simulated clock's ``advance``);
        default :func:`time.sleep`.
    """

    def __init__(self, controller, faults=(), *, advance: Callable[[float], None] | None = None):
        self.controller = controller
        self.faults = [f for f in faults if f.kind in CONTROLLER_FAULTS]
        self.advance = advance or time.sleep
        self.preview_steps = getattr(controller, "preview_steps", 1)
        self.last_info = ControllerInfo()
        self._k = -1

    def reset(self, y_past: np.ndarray, u_past: np.ndarray) -> None:
        """Reset the wrapped controller (shapes (h, 2), N and V)."""
        self.controller.reset(y_past, u_past)

    def step(self, y_measured: np.ndarray, reference_future: np.ndarray) -> np.ndarray:
        """The wrapped controller's command (2,) V, corrupted by the faults active now."""
        self._k += 1
        u = self.controller.step(y_measured, reference_future)
        self.last_info = self.controller.last_info
        for f in self.faults:
            if not f.active(self._k):
                continue
            if f.kind == "nan_command":
                u = np.array([np.nan, u[1]])
            elif f.kind == "raise":
                raise RuntimeError(f"injected controller fault at step {self._k}")
            elif f.kind == "overrun":
                self.advance(f.magnitude or 0.05)
        return u


class RecordingMachine(MachineWrapper):
    """Passes everything through to ``machine`` and records each command written.

    Attributes
    ----------
    commands_V : list of ndarray
        Every command written, in order.
    write_times_s : list of float
        ``timer()`` at each write.
    """

    def __init__(self, machine, timer: Callable[[], float] | None = None) -> None:
        super().__init__(machine)
        self.timer = timer or time.perf_counter
        self.commands_V: list[np.ndarray] = []
        self.write_times_s: list[float] = []
        self.reads = 0

    def connect(self) -> np.ndarray:
        """Connect the wrapped machine and remember the command it applies, V."""
        u = self.machine.connect()
        self.initial_command_V = np.asarray(u, dtype=float).copy()
        return u

    def read(self) -> tuple[np.ndarray, int]:
        """The wrapped machine's reading, N, and counter."""
        self.reads += 1
        return self.machine.read()

    def write(self, u_V: np.ndarray) -> None:
        """Record the command, then pass it on, V."""
        self.commands_V.append(np.array(u_V, dtype=float, copy=True))
        self.write_times_s.append(self.timer())
        self.machine.write(u_V)


def random_faults(
    rng: np.random.Generator, n_periods: int, *, rate_per_period: float = 2e-4,
    kinds: tuple[str, ...] = MEASUREMENT_FAULTS + CONTROLLER_FAULTS,
) -> list[Fault]:
    """Faults at random times (Poisson, ``rate_per_period``), random kinds, cells and lengths.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_periods : int
        Length of the run, periods.
    rate_per_period : float
        Expected faults per period.
    kinds : tuple of str

    Returns
    -------
    list of Fault
        Sorted by start; lengths 1 to 8 periods (frozen: 60 to 120, to be detected).
    """
    n = int(rng.poisson(rate_per_period * n_periods))
    starts = np.sort(rng.integers(100, max(101, n_periods - 200), size=n))
    faults = []
    for s in starts:
        kind = str(rng.choice(kinds))
        cell = [0, 1, None][int(rng.integers(3))]
        length = int(rng.integers(60, 121)) if kind == "frozen" else int(rng.integers(1, 9))
        mag = {"spike": 20.0, "out_of_range": 500.0, "overrun": 0.05}.get(kind, 0.0)
        faults.append(Fault(kind, int(s), length, cell, mag))
    return faults
