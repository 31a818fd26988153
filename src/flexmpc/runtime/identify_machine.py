"""Identification on the machine: the pulse-train excitation run under the supervisor.

The machine is engaged as for a run (touchdown, hand-over), then a scripted controller plays the
pulse train of the command region while the supervisor checks every reading and command (limits,
rate, faults); any fault, or a force above the stated force range, aborts the excitation (``SAFE``)
and no dataset is written.  The periods of the excitation are the dataset: ``y(k)`` and the
command ``u(k)`` sent after it, as :mod:`flexmpc.ident.dataset` records them, with where it came
from (machine, date, tare, command region, force range) in the Parquet file's metadata.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexmpc._io import atomic_path
from flexmpc._limits import RETRACT_V
from flexmpc.control.protocol import ControllerInfo
from flexmpc.errors import InputError
from flexmpc.ident.dataset import IdentData, read_dataset
from flexmpc.ident.excitation import pulse_train
from flexmpc.ident.identify import data_region
from flexmpc.runtime.checks import limit_command
from flexmpc.runtime.engagement import EngagementConfig
from flexmpc.runtime.runner import Runner
from flexmpc.runtime.supervisor import InlineCall, State, Supervisor, SupervisorConfig
from flexmpc.runtime.timing import default_clock
from flexmpc.sim.references import ConstantReference

__all__ = ["MachineExcitation", "PacedPlant", "ScriptedController", "excite_machine",
           "write_machine_dataset"]

#: Key of the source record in a machine dataset's Parquet schema metadata.
SOURCE_KEY = b"flexmpc.source"


class ScriptedController:
    """Plays a command sequence, one row per step (the excitation); holds the last row after."""

    preview_steps = 1

    def __init__(self, u_V: np.ndarray) -> None:
        self.u_V = np.asarray(u_V, dtype=float)
        self.k = 0
        self.last_info = ControllerInfo()

    def reset(self, y_past: np.ndarray, u_past: np.ndarray) -> None:
        self.k = 0

    def step(self, y_measured: np.ndarray, reference_future: np.ndarray) -> np.ndarray:
        u = self.u_V[min(self.k, self.u_V.shape[0] - 1)]
        self.k += 1
        return u.copy()

    @property
    def done(self) -> bool:
        return self.k >= self.u_V.shape[0]


@dataclass(frozen=True)
class MachineExcitation:
    """What to play on the machine.

    Attributes
    ----------
    ranges_V : tuple of (low, high)
        Command box per end, V (given, or ``region.box_V``).
    force_range_N : tuple of float
        Forces the excitation must stay within, N: above ``high + margin_N`` it is aborted.
    n_samples : int
    pulse_s : float
    seed : int
    margin_N : float
    region : CommandRegion, optional
        The region found for ``force_range_N`` (:func:`flexmpc.ident.region.find_command_region`
        on the machine): its box is excited, keeping only pulses it accepts.
    """

    ranges_V: tuple[tuple[float, float], tuple[float, float]]
    force_range_N: tuple[float, float]
    n_samples: int = 6000
    pulse_s: float = 1.0
    seed: int = 0
    margin_N: float = 1.0
    region: Any = None

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.force_range_N)
        if not (0 <= lo < hi <= 100):
            raise InputError(f"--force-range-N {lo} {hi} must satisfy 0 <= LOW < HIGH <= 100")
        if self.n_samples < 200:
            raise InputError(f"--samples must be at least 200, got {self.n_samples}")


def excite_machine(machine, exc: MachineExcitation, *, clock=None, engagement=None,
                   config: SupervisorConfig | None = None, name: str = "", tare=None,
                   log=None) -> tuple[IdentData, dict]:
    """Engage, play the pulse train under the supervisor, lift off; the record and the run summary.

    Raises
    ------
    InputError
        When the excitation was aborted (a fault, or a force above the range), with the cause;
        or when the command region lies outside the machine's limits.
    """
    machine.connect()
    T = float(machine.control_period_s)
    lim = np.asarray(machine.input_limits_V, dtype=float)
    for k, (lo, hi) in enumerate(exc.ranges_V):
        if not (lim[k, 0] <= lo < hi <= lim[k, 1]):
            raise InputError(
                f"command region {lo} {hi} V of the {'inner' if k == 0 else 'outer'} end must lie "
                f"within the machine's limits {lim[k].tolist()} V"
            )
    accept = exc.region.accepts if exc.region is not None else None
    u = pulse_train(exc.n_samples, period_s=T, pulse_s=exc.pulse_s, ranges_V=exc.ranges_V,
                    seed=exc.seed, accept=accept)
    script = ScriptedController(u)
    eng = engagement or EngagementConfig(
        handover_N=max(1.0, float(exc.force_range_N[0])), liftoff_N=max(1.5, float(exc.force_range_N[0]))
    )
    base = config or SupervisorConfig()
    cfg = SupervisorConfig(**{**{f: getattr(base, f) for f in base.__dataclass_fields__},
                              "engagement": eng, "tracking_loss": False})
    clock = clock or default_clock(machine)
    sup = Supervisor(script, lim, T, config=cfg, call=InlineCall(clock.now), timer=clock.now)
    rows_y: list[np.ndarray] = []
    rows_u: list[np.ndarray] = []
    hi = float(exc.force_range_N[1]) + exc.margin_N

    def watch(runner: Runner, t_s: float) -> None:
        if sup.state is State.RUNNING and sup.last_source == "primary":
            y = runner._last_y
            if np.any(y > hi):
                sup.disarm(t_s, f"excitation aborted: force {y.max():.2f} N above the force range "
                           f"{exc.force_range_N[1]} N (+{exc.margin_N} N)")
                return
            rows_y.append(y.copy())
            rows_u.append(sup.last_command_V)
            if script.done:
                runner.request_stop("excitation done")

    runner = Runner(machine, sup, ConstantReference(max(1.0, float(exc.force_range_N[0])),
                                                    duration_s=1e9),
                    clock=clock, on_period=watch, log=log, keep_trace=False)
    budget_s = exc.n_samples * T + eng.approach_timeout_s + 30.0
    res = runner.run(budget_s)
    s = res.summary
    if s["stop_cause"] != "excitation done" or s["final_state"] != "DISARMED" or \
            len(rows_y) < exc.n_samples:
        faults = [t["cause"] for t in s["transitions"] if t["to"] in ("SAFE", "FALLBACK")]
        why = faults[0] if faults else s["stop_cause"]
        raise InputError(
            f"identification on the machine aborted after {len(rows_y)} of {exc.n_samples} "
            f"samples: {why}"
        )
    Y, U = np.array(rows_y), np.array(rows_u)
    source = {
        "machine": name,
        "date_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "tare": None if tare is None else {"offsets_N": list(tare.offsets_N),
                                           "time_utc": tare.time_utc,
                                           "web_tension_N": tare.web_tension_N},
        "command_region_V": [list(map(float, r)) for r in exc.ranges_V],
        "force_range_N": [float(v) for v in exc.force_range_N],
        "seed": exc.seed, "pulse_s": exc.pulse_s,
        # measured every period (AppliedCommandSeq); the model file carries it to the run
        "loop_delay_periods": s["loop_delay_periods"]["design_periods"],
    }
    data = IdentData(np.arange(Y.shape[0]) * T, U, Y, T, source)
    region = exc.region if exc.region is not None else data_region(
        data, source="explicit_box", box_V=exc.ranges_V)
    data.source["region"] = region.to_dict()
    return data, s


def write_machine_dataset(data: IdentData, path: str | Path) -> Path:
    """Write a machine dataset to Parquet (atomically) with its source in the metadata; the
    file is read back and validated by :func:`flexmpc.ident.read_dataset`."""
    # lazy: pyarrow only for writing a dataset file
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if path.suffix.lower() != ".parquet":
        raise InputError(f"--save-data {str(path)!r} must end in .parquet for a machine dataset")
    table = pa.Table.from_pandas(data.to_frame(), preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[SOURCE_KEY] = json.dumps(data.source).encode()
    table = table.replace_schema_metadata(meta)
    with atomic_path(path, suffix=".parquet") as tmp:
        pq.write_table(table, tmp)
    read_dataset(path, period_s=data.period_s)  # the file is what identify --data takes
    return path


class PacedPlant:
    """A machine as a ``Plant`` for the static sweep of the region finder: each ``step`` is one
    period (paced by ``clock``), its command rate-limited, and a force above ``max_force_N``
    aborts the sweep (the roller is retracted before the error is raised).

    Parameters
    ----------
    machine : Machine
        Connected.
    max_force_N : float
    max_rate_V_per_s : float
    retract_V : tuple of float
    clock : WallClock or SimulatedClock, optional
    """

    def __init__(self, machine, *, max_force_N: float, max_rate_V_per_s: float = 20.0,
                 retract_V=RETRACT_V, clock=None) -> None:
        self.machine = machine
        self.control_period_s = float(machine.control_period_s)
        self.input_limits_V = np.asarray(machine.input_limits_V, dtype=float)
        self.max_force_N = float(max_force_N)
        self.retract_V = np.asarray(retract_V, dtype=float)
        self._step_V = np.full(2, max_rate_V_per_s * self.control_period_s)
        self._clock = clock or default_clock(machine)
        self._t0 = self._clock.now()
        self._k = 0
        self._u = np.asarray(machine.initial_command_V, dtype=float)
        if not np.all(np.isfinite(self._u)):
            self._u = self.retract_V.copy()

    def reset(self, *, seed: int | None = None) -> np.ndarray:
        """A machine is not reset: the current reading."""
        return np.asarray(self.machine.read()[0], dtype=float)

    def _period(self, u: np.ndarray) -> np.ndarray:
        self._k += 1
        self._clock.sleep_until(self._t0 + self._k * self.control_period_s)
        self._u = limit_command(np.asarray(u, dtype=float), self._u, self.input_limits_V,
                                self._step_V)
        self.machine.write(self._u)
        return np.asarray(self.machine.read()[0], dtype=float)

    def step(self, u: np.ndarray) -> np.ndarray:
        """One paced, rate-limited period under ``u``; the reading after it."""
        y = self._period(u)
        if not np.all(np.isfinite(y)) or np.any(y > self.max_force_N):
            self.retract()
            raise InputError(
                f"static sweep aborted: force {np.nanmax(y):.2f} N above {self.max_force_N:.2f} N "
                "(the force range and its margin) or not finite"
            )
        return y

    def retract(self) -> None:
        """Ramp to the retract command."""
        for _ in range(10_000):
            if np.allclose(self._u, self.retract_V):
                break
            self._period(self.retract_V)


def record_on_machine(machine, *, force_range_N, max_split_N: float, ranges_V=None,
                      n_samples: int, seed: int = 0, tare=None, name: str = "",
                      margin_N: float = 1.0, sweep_margin_N: float = 2.5,
                      clock=None) -> tuple[IdentData, dict]:
    """The whole identification experiment on a connected machine: the command region (the
    region finder's static sweep of the machine, paced and force-limited, unless ``ranges_V``
    gives the box), then :func:`excite_machine`.  The sweep is aborted above the force range's
    high end plus ``sweep_margin_N`` (its first grid is the paper's box, about 9-17 N on the
    twin, whatever the range), the excitation above the high end plus ``margin_N``.

    Returns
    -------
    IdentData, dict
        The record (its ``source`` says where it came from) and the excitation run's summary.
    """
    # lazy: the region finder is needed only when no explicit box is given
    from flexmpc.ident.region import find_command_region

    clock = clock or default_clock(machine)
    region = None
    if ranges_V is None:
        plant = PacedPlant(machine, max_force_N=float(force_range_N[1]) + sweep_margin_N,
                           clock=clock)
        region = find_command_region(plant, tuple(force_range_N), max_split_N, seed=seed)
        ranges_V = region.box_V
    exc = MachineExcitation(
        ranges_V=tuple(tuple(float(v) for v in r) for r in np.asarray(ranges_V, dtype=float)),
        force_range_N=tuple(float(v) for v in force_range_N), n_samples=n_samples, seed=seed,
        margin_N=margin_N, region=region,
    )
    return excite_machine(machine, exc, clock=clock, name=name, tare=tare)
