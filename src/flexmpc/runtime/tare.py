"""Zero the load cells: the mean reading with the roller retracted and the web at running tension.

:func:`measure_tare` ramps the machine to the retract command, lets it settle, averages the
readings and refuses when they are not steady (spread, drift, or the web tension moving) or look
like contact.  The offsets are stored with the time and the web tension (:class:`Tare`, JSON) and
subtracted from every reading by :class:`TaredMachine`.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from flexmpc import _io
from flexmpc._io import write_json
from flexmpc._limits import RETRACT_V
from flexmpc._validate import check_number
from flexmpc.errors import InputError
from flexmpc.runtime.checks import limit_command
from flexmpc.runtime.machine import MachineWrapper, machine_extras
from flexmpc.runtime.timing import default_clock

__all__ = ["Tare", "TareLimits", "TaredMachine", "measure_tare"]


@dataclass(frozen=True)
class TareLimits:
    """When readings are steady enough to tare on.

    Attributes
    ----------
    settle_s : float
        Wait at the retract command before averaging, s.
    duration_s : float
        Averaging time, s.
    max_std_N : float
        Largest standard deviation of a cell, N (the twin's cells at the retract command spread
        about 0.06 N: noise, quantisation and the wrap load of the tension ripple).
    max_drift_N : float
        Largest change of a cell's mean between the first and the second half, N.
    max_offset_N : float
        Largest offset accepted, N (more: the roller touches, or the cell is broken).
    max_tension_std_N : float
        Largest standard deviation of the web tension, where the machine reports it, N.
    """

    settle_s: float = 0.5
    duration_s: float = 2.0
    max_std_N: float = 0.1
    max_drift_N: float = 0.05
    max_offset_N: float = 3.0
    max_tension_std_N: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            check_number(f.name, getattr(self, f.name), 0.0, low_open=True)


@dataclass(frozen=True)
class Tare:
    """Zero offsets of the two load cells.

    Attributes
    ----------
    offsets_N : tuple of float
        Subtracted from the readings (inner, outer), N.
    time_utc : str
        When the tare was taken (ISO 8601).
    web_tension_N : float or None
        Mean web tension while taring, N (``None``: the machine does not report it).
    std_N : tuple of float
        Standard deviation of each cell while taring, N.
    samples : int
    machine : str
    """

    offsets_N: tuple[float, float]
    time_utc: str
    web_tension_N: float | None
    std_N: tuple[float, float]
    samples: int
    machine: str = ""

    def save(self, path: str | Path) -> Path:
        """Write the tare as JSON (atomically)."""
        write_json(path, {"format": "flexmpc-tare", "version": 1, **asdict(self)})
        return Path(path)

    @classmethod
    def load(cls, path: str | Path, option: str = "--tare") -> Tare:
        """Read a tare file written by :meth:`save` (a regular file of at most
        :data:`flexmpc._io.MAX_JSON_BYTES`)."""
        p = _io.check_path(path, option)
        text = _io.read_text_bounded(p, max_bytes=_io.MAX_JSON_BYTES, what=option, kind="JSON")
        try:
            d = json.loads(text)
            if d.get("format") != "flexmpc-tare":
                raise ValueError("not a flexmpc tare file")
            off = tuple(float(v) for v in d["offsets_N"])
            if len(off) != 2 or not all(math.isfinite(v) for v in off):
                raise ValueError("offsets_N must be two finite forces")
            return cls(off, str(d["time_utc"]), d.get("web_tension_N"),
                       tuple(float(v) for v in d["std_N"]), int(d["samples"]),
                       str(d.get("machine", "")))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{option} {str(p)!r}: {exc}") from None


def measure_tare(machine, *, limits: TareLimits | None = None, retract_V=RETRACT_V,
                 retract_rate_V_per_s: float = 20.0, clock=None, name: str = "") -> Tare:
    """Ramp ``machine`` to ``retract_V``, settle, average the cells; refuse when not steady.

    Parameters
    ----------
    machine : Machine
        Connected or not (connected here).
    limits : TareLimits, optional
    retract_V : tuple of float
    retract_rate_V_per_s : float
    clock : WallClock or SimulatedClock, optional
        Paces the periods (default: the wall clock, simulated time for a lock-step machine).
    name : str
        The machine's name for the record.

    Raises
    ------
    InputError
        When the readings are not steady, with the figures.
    """
    lim = limits or TareLimits()
    u = np.asarray(machine.connect(), dtype=float)
    clock = clock or default_clock(machine)
    T = float(machine.control_period_s)
    retract = np.asarray(retract_V, dtype=float)
    if not np.all(np.isfinite(u)):
        u = retract.copy()
    step = np.full(2, retract_rate_V_per_s * T)
    lim_V = np.asarray(machine.input_limits_V, dtype=float)
    n_settle = int(math.ceil(lim.settle_s / T))
    n_avg = max(10, int(math.ceil(lim.duration_s / T)))
    ys, tension = [], []
    t0 = clock.now()
    k = 0
    while True:
        clock.sleep_until(t0 + k * T)
        y, _ = machine.read()
        if np.allclose(u, retract):
            if n_settle > 0:
                n_settle -= 1
            else:
                ys.append(np.asarray(y, dtype=float).copy())
                tension.append(float(machine_extras(machine).get("web_tension_N", math.nan)))
                if len(ys) >= n_avg:
                    break
        u = limit_command(retract, u, lim_V, step)
        machine.write(u)
        k += 1
    Y = np.array(ys)
    if not np.all(np.isfinite(Y)):
        raise InputError("tare refused: a load cell read a non-finite value")
    mean, std = Y.mean(axis=0), Y.std(axis=0)
    h = Y.shape[0] // 2
    drift = np.abs(Y[h:].mean(axis=0) - Y[:h].mean(axis=0))
    tens = np.array(tension)
    tens_std = float(np.std(tens)) if np.all(np.isfinite(tens)) else math.nan
    problems = []
    if np.any(std > lim.max_std_N):
        problems.append(f"spread {std[0]:.3f} / {std[1]:.3f} N above {lim.max_std_N} N")
    if np.any(drift > lim.max_drift_N):
        problems.append(f"drift {drift[0]:.3f} / {drift[1]:.3f} N above {lim.max_drift_N} N")
    if np.any(np.abs(mean) > lim.max_offset_N):
        problems.append(
            f"offset {mean[0]:.3f} / {mean[1]:.3f} N above {lim.max_offset_N} N (roller touching?)"
        )
    if math.isfinite(tens_std) and tens_std > lim.max_tension_std_N:
        problems.append(f"web tension moving (std {tens_std:.2f} N above {lim.max_tension_std_N} N)")
    if problems:
        raise InputError("tare refused, the readings are not steady: " + "; ".join(problems))
    return Tare(
        offsets_N=(float(mean[0]), float(mean[1])),
        time_utc=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        web_tension_N=float(tens.mean()) if math.isfinite(tens_std) else None,
        std_N=(float(std[0]), float(std[1])), samples=int(Y.shape[0]), machine=name,
    )


class TaredMachine(MachineWrapper):
    """A machine whose readings have the tare's offsets subtracted."""

    def __init__(self, machine, tare: Tare) -> None:
        super().__init__(machine)
        self.tare = tare
        self._off = np.asarray(tare.offsets_N, dtype=float)

    @property
    def initial_command_V(self) -> np.ndarray:
        return self.machine.initial_command_V

    @property
    def mode(self) -> str:
        return getattr(self.machine, "mode", "")

    def reconnect_within(self, timeout_s: float) -> np.ndarray:
        within = getattr(self.machine, "reconnect_within", None)
        return within(timeout_s) if within is not None else self.machine.reconnect()

    def read(self) -> tuple[np.ndarray, int]:
        y, seq = self.machine.read()
        return np.asarray(y, dtype=float) - self._off, seq

