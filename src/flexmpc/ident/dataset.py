"""Identification datasets: collection from any ``Plant``, Parquet/CSV files, validation, split.

A dataset is a record of commands ``u`` (V) and load-cell forces ``y`` (N) sampled every
``period_s``: ``y[k]`` is measured at ``time_s[k]`` and ``u[k]`` is applied right after, for one
period, so ``y[k + 1]`` is the plant's answer to ``u[k]`` (and the NARX features of sample ``k``
hold ``u(k-1), u(k-2)``).  Files have the columns :data:`COLUMNS`.
"""

from __future__ import annotations

import hashlib
import inspect
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexmpc._tables import write_frame
from flexmpc.errors import InputError
from flexmpc.ident.scaling import as_signal

__all__ = [
    "COLUMNS",
    "MIN_SAMPLES",
    "IdentData",
    "collect",
    "read_dataset",
    "write_dataset",
    "validate_frame",
    "data_sha256",
    "check_excitation",
    "MAX_SAMPLES",
    "U_RANGE_V",
    "Y_RANGE_N",
]

#: Columns of a dataset file, in order.
COLUMNS = ("time_s", "u_inner_V", "u_outer_V", "force_inner_N", "force_outer_N")
#: Fewest samples a dataset may have (enough for lags, a validation split and a test split).
MIN_SAMPLES = 200
#: Allowed relative deviation of a time step from the sample period.
PERIOD_RTOL = 0.01
#: Most samples a dataset file may have (10,000 s at 10 ms): bounds the fit's memory and time.
MAX_SAMPLES = 1_000_000
#: Commands a record may hold, V: any amplifier flexmpc models lies within +-10 V.
U_RANGE_V = (-10.0, 10.0)
#: Forces a record may hold, N: the module's load cells read tens of newtons; +-1000 N is far
#: beyond any and still catches a file in the wrong unit (mN) or a corrupt column.
Y_RANGE_N = (-1000.0, 1000.0)
#: Largest condition number of the (standardised) NARX regression a fit accepts.
MAX_CONDITION = 1e8
#: Smallest standard deviation of each command and force over a record, in its unit.
MIN_STD = {"u_inner_V": 1e-3, "u_outer_V": 1e-3, "force_inner_N": 1e-3, "force_outer_N": 1e-3}


def check_excitation(u: np.ndarray, y: np.ndarray, n_y: int = 2, n_u: int = 2,
                     *, name: str = "data") -> float:
    """Refuse a record that cannot identify anything: a constant signal or a degenerate regression.

    The NARX regression of the one-step fit has the lagged forces and commands as its columns;
    each command and force must vary (standard deviation at least :data:`MIN_STD`) and the
    standardised regression matrix must be well conditioned (condition number at most
    :data:`MAX_CONDITION`), else its weights are not determined by the data.

    Parameters
    ----------
    u, y : ndarray, shape (n, 2)
        Commands, V, and forces, N.
    n_y, n_u : int
        Lags of the network.
    name : str

    Returns
    -------
    float
        The condition number.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    for arr, cols in ((u, ("u_inner_V", "u_outer_V")), (y, ("force_inner_N", "force_outer_N"))):
        for k, col in enumerate(cols):
            sd = float(np.std(arr[:, k]))
            if not sd >= MIN_STD[col]:
                raise InputError(
                    f"{name}: column {col!r} does not vary (standard deviation {sd:.3g}, at least "
                    f"{MIN_STD[col]:g} is needed): without excitation nothing can be identified"
                )
    lag = max(n_y, n_u)
    n = u.shape[0]
    cols = [y[lag - i : n - i] for i in range(1, n_y + 1)] + [u[lag - i : n - i] for i in range(1, n_u + 1)]
    x = np.hstack(cols)
    x = (x - x.mean(axis=0)) / x.std(axis=0)
    sv = np.linalg.svd(x, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    if not cond <= MAX_CONDITION:
        raise InputError(
            f"{name}: the regression of the lagged forces and commands is degenerate (condition "
            f"number {cond:.3g} > {MAX_CONDITION:g}): the commands do not excite the forces "
            "independently; record a pulse train (flexmpc identify without --data does)"
        )
    return cond


def data_sha256(u: np.ndarray, y: np.ndarray) -> str:
    """SHA-256 of a record's commands and forces as little-endian float64 (shape included)."""
    h = hashlib.sha256()
    for a in (u, y):
        a = np.ascontiguousarray(a, dtype="<f8")
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class IdentData:
    """A record of commands and forces.

    Attributes
    ----------
    time_s : ndarray, shape (n,)
        Sample times, s, increasing by ``period_s``.
    u : ndarray, shape (n, 2)
        Commands (inner, outer), V.
    y : ndarray, shape (n, 2)
        Load-cell forces (inner, outer), N.
    period_s : float
        Sample period, s.
    source : dict
        Where it came from (``{"plant_params": ...}`` for the twin, ``{"file": ...}``).
    """
    time_s: np.ndarray
    u: np.ndarray
    y: np.ndarray
    period_s: float
    source: dict[str, Any]

    def __post_init__(self) -> None:
        u = as_signal("u", self.u)
        y = as_signal("y", self.y)
        t = np.asarray(self.time_s, dtype=float)
        if t.shape != (u.shape[0],) or y.shape != u.shape:
            raise InputError(
                f"time_s {t.shape}, u {u.shape} and y {y.shape} must have n, (n, 2), (n, 2) rows"
            )
        if not (np.isfinite(self.period_s) and self.period_s > 0):
            raise InputError(f"period_s must be positive, got {self.period_s!r}")
        for name, a in (("time_s", t), ("u", u), ("y", y)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.u.shape[0])

    def sha256(self) -> str:
        """SHA-256 of ``u`` and ``y`` (see :func:`data_sha256`)."""
        return data_sha256(self.u, self.y)

    def slice(self, start: int, stop: int) -> IdentData:
        """Samples ``start:stop``."""
        return IdentData(
            self.time_s[start:stop].copy(), self.u[start:stop].copy(), self.y[start:stop].copy(),
            self.period_s, dict(self.source),
        )

    def split(self, test_fraction: float = 0.2) -> tuple[IdentData, IdentData]:
        """Chronological split: the first ``1 - test_fraction`` for training, the rest for testing.

        Parameters
        ----------
        test_fraction : float
            In (0, 0.9]; the paper uses 0.2.
        """
        if not (isinstance(test_fraction, (int, float)) and 0.0 < test_fraction <= 0.9):
            raise InputError(f"test_fraction must be in (0, 0.9], got {test_fraction!r}")
        n_test = int(round(test_fraction * self.n_samples))
        n_train = self.n_samples - n_test
        if n_test < 20 or n_train < 20:
            raise InputError(
                f"a split of {self.n_samples} samples with test_fraction={test_fraction} leaves "
                f"{n_train} training and {n_test} test samples; at least 20 each are needed"
            )
        return self.slice(0, n_train), self.slice(n_train, self.n_samples)

    def to_frame(self):
        """The record as a pandas DataFrame with the columns :data:`COLUMNS`."""
        # lazy: pandas is slow to import; only tables and files need it
        import pandas as pd

        return pd.DataFrame(
            {
                "time_s": self.time_s,
                "u_inner_V": self.u[:, 0],
                "u_outer_V": self.u[:, 1],
                "force_inner_N": self.y[:, 0],
                "force_outer_N": self.y[:, 1],
            },
            columns=list(COLUMNS),
        )


def collect(plant: Any, u: np.ndarray, *, seed: int | None = None) -> IdentData:
    """Run commands on a plant and record its readings.

    Parameters
    ----------
    plant : Plant
        ``reset`` starts it (at the equilibrium of ``u[0]`` when it takes ``u0_V``, as the twin
        does); ``y[0]`` is the reset reading and ``y[k] = plant.step(u[k - 1])``.
    u : ndarray, shape (n, 2)
        Commands, V.
    seed : int, optional
        Passed to ``plant.reset``.

    Returns
    -------
    IdentData
    """
    u = as_signal("u", u, min_rows=2)
    lim = np.asarray(plant.input_limits_V, dtype=float)
    out = (u < lim[:, 0]) | (u > lim[:, 1])
    if out.any():
        row, col = np.argwhere(out)[0]
        raise InputError(
            f"u[{row}, {col}] = {u[row, col]} V is outside the plant's limits {lim[col].tolist()} V"
        )
    kwargs: dict[str, Any] = {"seed": seed}
    if "u0_V" in inspect.signature(plant.reset).parameters:
        kwargs["u0_V"] = u[0]
    n = u.shape[0]
    y = np.empty((n, 2))
    y[0] = plant.reset(**kwargs)
    for k in range(1, n):
        y[k] = plant.step(u[k - 1])
    period = float(plant.control_period_s)
    source: dict[str, Any] = {"plant": type(plant).__name__}
    params = getattr(plant, "params", None)
    if params is not None and hasattr(params, "to_dict"):
        source["plant_params"] = params.to_dict()
    if getattr(params, "loop_delay_periods", None) is not None:
        source["loop_delay_periods"] = int(params.loop_delay_periods)  # the twin's own
    return IdentData(np.arange(n) * period, u, y, period, source)


def validate_frame(
    frame: Any,
    *,
    period_s: float | None = None,
    min_samples: int = MIN_SAMPLES,
    name: str = "dataset",
) -> IdentData:
    """Check a table of the columns :data:`COLUMNS` and turn it into an :class:`IdentData`.

    Refused, with the row (counted from 0 over the data rows) and column named: a missing
    column, a non-numeric or NaN/infinite value, a time that does not increase, a time step off
    the sample period by more than 1 %, and fewer than ``min_samples`` rows.  Other columns are
    ignored.

    Parameters
    ----------
    frame : pandas.DataFrame
    period_s : float, optional
        Expected sample period, s; default: the first time step.
    min_samples : int
    name : str
        How to call the table in messages (e.g. the file name).

    Returns
    -------
    IdentData
    """
    # lazy: pandas is slow to import; only tables and files need it
    import pandas as pd

    missing = [c for c in COLUMNS if c not in frame.columns]
    if missing:
        raise InputError(
            f"{name}: column {missing[0]!r} is missing; the columns must be {', '.join(COLUMNS)}"
        )
    n = len(frame)
    if n < min_samples:
        raise InputError(f"{name}: {n} rows, too few samples; at least {min_samples} are needed")
    values = np.empty((n, len(COLUMNS)))
    for j, col in enumerate(COLUMNS):
        raw = frame[col]
        num = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(num)
        if bad.any():
            row = int(np.argmax(bad))
            raise InputError(
                f"{name}: row {row}, column {col!r}: {raw.iloc[row]!r} is not a finite number"
            )
        values[:, j] = num
    for j, (col, (lo, hi)) in enumerate(zip(COLUMNS[1:], (U_RANGE_V, U_RANGE_V, Y_RANGE_N, Y_RANGE_N),
                                            strict=True), start=1):
        out = (values[:, j] < lo) | (values[:, j] > hi)
        if out.any():
            row = int(np.argmax(out))
            unit = "V" if col.endswith("_V") else "N"
            raise InputError(
                f"{name}: row {row}, column {col!r}: {values[row, j]:.6g} {unit} is outside the "
                f"physical range [{lo:g}, {hi:g}] {unit}"
            )
    t = values[:, 0]
    dt = np.diff(t)
    nonmono = dt <= 0
    if nonmono.any():
        row = int(np.argmax(nonmono)) + 1
        raise InputError(
            f"{name}: row {row}, column 'time_s': {t[row]} s does not increase from {t[row - 1]} s "
            f"(row {row - 1})"
        )
    if period_s is None:
        period_s = float(dt[0])
    elif not (np.isfinite(period_s) and period_s > 0):
        raise InputError(f"period_s must be positive, got {period_s!r}")
    off = np.abs(dt - period_s) > PERIOD_RTOL * period_s
    if off.any():
        row = int(np.argmax(off)) + 1
        raise InputError(
            f"{name}: row {row}, column 'time_s': step {dt[row - 1]:.6g} s from row {row - 1} "
            f"differs from the sample period {period_s:.6g} s by more than {PERIOD_RTOL:.0%}"
        )
    return IdentData(t, values[:, 1:3], values[:, 3:5], float(period_s), {"file": name})


def read_dataset(
    path: str | Path, *, period_s: float | None = None, min_samples: int = MIN_SAMPLES,
    max_samples: int = MAX_SAMPLES, what: str = "dataset",
) -> IdentData:
    """Read and validate a Parquet or CSV dataset (see :func:`validate_frame`).

    The file is read through :func:`flexmpc._io.read_bounded` (a regular file of at most
    :data:`~flexmpc._io.MAX_DATASET_BYTES`) and parsed from memory; its rows are counted before
    the table is built (a Parquet file's from its footer), only the columns :data:`COLUMNS` are
    read, and a Parquet column of them must be of a number type, so that what the table inflates
    to is bounded by the rows.

    Parameters
    ----------
    path : path ending in ``.parquet`` or ``.csv``
    period_s : float, optional
        Expected sample period, s (e.g. the plant's control period).
    min_samples, max_samples : int
        Fewest and most rows accepted (the rows are counted before the table is read).
    what : str
        Names the file in messages (``"--data"`` on the command line).

    Returns
    -------
    IdentData
    """
    # lazy: pandas is slow to import; only tables and files need it
    import io

    import pandas as pd

    from flexmpc import _io

    path = _io.check_path(path, what)
    suffix = path.suffix.lower()
    label = f"{what} {str(path)!r}"
    if suffix not in (".parquet", ".csv"):
        raise InputError(f"{label} must end in .parquet or .csv")
    raw = _io.read_bounded(path, max_bytes=_io.MAX_DATASET_BYTES, what=what)
    source: dict = {}
    try:
        if suffix == ".parquet":
            # lazy: pyarrow is slow to import; only Parquet files need it
            import pyarrow as pa
            import pyarrow.parquet as pq

            pf = pq.ParquetFile(pa.BufferReader(raw))
            rows = pf.metadata.num_rows
            if rows > max_samples:
                raise InputError(f"{label} has {rows} rows; at most {max_samples}")
            schema = pf.schema_arrow
            cols = [c for c in COLUMNS if c in schema.names]
            for c in cols:  # numbers only: rows x columns x 8 bytes is then all it inflates to
                typ = schema.field(c).type
                if not (pa.types.is_integer(typ) or pa.types.is_floating(typ)):
                    raise InputError(f"{label}: column {c!r} is of type {typ}; a dataset "
                                     "holds numbers")
            source = _recorded_source(schema.metadata)
            frame = pf.read(columns=cols).to_pandas()
        else:
            frame = pd.read_csv(io.BytesIO(raw), nrows=max_samples + 1,
                                usecols=lambda c: c in COLUMNS)
            if len(frame) > max_samples:
                raise InputError(f"{label} has more than {max_samples} rows")
    except InputError:
        raise
    except Exception as exc:  # pyarrow and the CSV parser raise many kinds
        raise InputError(f"{label} is unreadable: {type(exc).__name__}: {exc}") from None
    data = validate_frame(frame, period_s=period_s, min_samples=min_samples, name=path.name)
    return IdentData(data.time_s, data.u, data.y, data.period_s,
                     {"file": str(path), **source})


def _recorded_source(meta: dict | None) -> dict:
    """Where a Parquet dataset came from, as its writer recorded it (a machine dataset's
    ``flexmpc.source`` schema metadata: machine, date, tare, command region); ``{}`` if none."""
    raw = (meta or {}).get(b"flexmpc.source")
    if raw is None:
        return {}
    try:
        src = json.loads(raw)
    except ValueError:
        return {}
    return src if isinstance(src, dict) else {}


def write_dataset(data: IdentData, path: str | Path) -> Path:
    """Write ``data`` to ``path`` (``.parquet`` or ``.csv``) atomically."""
    return write_frame(data.to_frame(), path, what="dataset")
