"""What the runner talks to: a machine that is read and written once per period.

:class:`Machine` is the runner's view of a plant; :class:`SimulatedMachine` wraps any
:class:`~flexmpc.plant.Plant` (the twin), and :class:`~flexmpc.runtime.opcua_client.OpcUaMachine`
a real machine or ``flexmpc serve-twin`` over OPC UA.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from flexmpc.plant.protocol import Plant

__all__ = ["Machine", "MachineConnectionError", "MachineWrapper", "SimulatedMachine", "machine_extras"]


class MachineConnectionError(ConnectionError):
    """The link to the machine is lost (a read or a write did not go through)."""


@runtime_checkable
class Machine(Protocol):
    """A machine sampled at ``control_period_s``.

    Attributes
    ----------
    control_period_s : float
    input_limits_V : ndarray, shape (2, 2)
    initial_command_V : ndarray, shape (2,)
        The command the machine applies now, V.
    """

    control_period_s: float
    input_limits_V: np.ndarray

    def connect(self) -> np.ndarray:
        """Open the link; return the command the machine applies now, shape (2,), V."""
        ...

    def read(self) -> tuple[np.ndarray, int]:
        """The latest reading (shape (2,), N) and the machine's measurement counter."""
        ...

    def write(self, u_V: np.ndarray) -> None:
        """Send the command for the coming period, shape (2,), V."""
        ...

    def reconnect(self) -> np.ndarray:
        """Re-open a lost link; return the command the machine applies now, V."""
        ...

    def close(self) -> None:
        """Close the link."""
        ...


class SimulatedMachine:
    """A :class:`~flexmpc.plant.Plant` as a machine: each write steps the plant one period.

    Parameters
    ----------
    plant : Plant
    seed : int, optional
        Passed to ``plant.reset`` on :meth:`connect`.
    start_V : array_like, shape (2,), optional
        The command the plant starts at (e.g. the retract command: the roller off the web);
        default the plant's ``initial_command_V``.
    simulated_time : bool
        Run the loop in simulated time (``mode`` ``"lockstep"``: each write steps the plant,
        as fast as it computes) instead of on the wall clock (``"realtime"``).
    """

    def __init__(self, plant: Plant, *, seed: int | None = None, start_V=None,
                 simulated_time: bool = False) -> None:
        self.plant = plant
        self.mode = "lockstep" if simulated_time else "realtime"
        self.seed = seed
        self.control_period_s = float(plant.control_period_s)
        self.input_limits_V = np.asarray(plant.input_limits_V, dtype=float)
        self._y = np.full(2, np.nan)
        self._seq = 0
        self._warm = False
        self._u = np.asarray(
            start_V if start_V is not None else
            getattr(plant, "initial_command_V", self.input_limits_V.mean(axis=1)), dtype=float
        )
        self._start = None if start_V is None else self._u.copy()

    @property
    def initial_command_V(self) -> np.ndarray:
        """The command applied now, V."""
        return self._u.copy()

    def connect(self) -> np.ndarray:
        """Reset the plant at its initial command; return that command, V.

        The first connect also steps the plant once before the reset, so that compiled kernels
        are ready before a real-time loop starts.
        """
        kw = {} if self._start is None else {"u0_V": self._start}
        if not self._warm:
            self.plant.reset(seed=self.seed, **kw)
            self.plant.step(self._u)
            self._warm = True
        self._y = np.asarray(self.plant.reset(seed=self.seed, **kw), dtype=float)
        self._seq = 0
        return self._u.copy()

    def read(self) -> tuple[np.ndarray, int]:
        """The last reading, N, and the number of periods stepped."""
        return self._y.copy(), self._seq

    def write(self, u_V: np.ndarray) -> None:
        """Step the plant one period under ``u_V``."""
        u = np.asarray(u_V, dtype=float)
        self._y = np.asarray(self.plant.step(u), dtype=float)
        self._u = u.copy()
        self._seq += 1

    def reconnect(self) -> np.ndarray:
        """Nothing to re-open; the command applied now, V."""
        return self._u.copy()

    def extras(self) -> dict:
        """The plant's faults (``"stroke_limit"``), for the twin the web's speed and tension,
        and the command counters: ``command_seq`` (the last command written, counted from 1)
        and ``applied_command_seq`` (the command the plant's last period applied, after its
        own I/O delay; 0 for none yet), as an OPC UA machine reports them."""
        d = int(getattr(getattr(self.plant, "params", None), "loop_delay_periods", 1) or 1)
        out = {"fault": ", ".join(getattr(self.plant, "faults", ())),
               "command_seq": self._seq, "applied_command_seq": max(0, self._seq - (d - 1))}
        for name in ("web_speed_mm_per_s", "web_tension_N"):
            v = getattr(self.plant, name, None)
            if v is not None:
                out[name] = float(v)
        return out

    def close(self) -> None:
        """Nothing to close."""


def machine_extras(machine) -> dict:
    """What a machine reports beside the forces, from its last read: ``fault`` (``""`` when
    none), ``web_speed_mm_per_s``, ``web_tension_N`` (absent where it does not report them)."""
    extras = getattr(machine, "extras", None)
    return extras() if extras is not None else {}


class MachineWrapper:
    """A :class:`Machine` that passes every call on to the machine it wraps.

    The base of the wrappers that change one part of a machine (the fault injection and the
    recorder of :mod:`flexmpc.runtime.faults`, the tare's offsets of
    :class:`~flexmpc.runtime.tare.TaredMachine`): they override what they change.

    Parameters
    ----------
    machine : Machine
        The wrapped machine (attribute ``machine``).
    """

    def __init__(self, machine) -> None:
        self.machine = machine

    @property
    def control_period_s(self) -> float:
        """The wrapped machine's period, s."""
        return self.machine.control_period_s

    @property
    def input_limits_V(self) -> np.ndarray:
        """The wrapped machine's limits, V, shape (2, 2)."""
        return self.machine.input_limits_V

    def connect(self) -> np.ndarray:
        """Connect the wrapped machine; the command it applies, V."""
        return self.machine.connect()

    def reconnect(self) -> np.ndarray:
        """Reconnect the wrapped machine; the command it applies, V."""
        return self.machine.reconnect()

    def read(self) -> tuple[np.ndarray, int]:
        """The wrapped machine's reading, N, and counter."""
        return self.machine.read()

    def write(self, u_V: np.ndarray) -> None:
        """Pass the command on, V."""
        self.machine.write(u_V)

    def extras(self) -> dict:
        """What the wrapped machine reports beside the forces."""
        return machine_extras(self.machine)

    def close(self) -> None:
        """Close the wrapped machine."""
        self.machine.close()
