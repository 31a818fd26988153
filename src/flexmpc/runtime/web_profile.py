"""Set-point profiles of the web transport: speed and tension over time, piecewise linear.

A profile is a table of ``(time_s, web_speed_mm_per_s, web_tension_N)`` rows; between rows the set
points are interpolated linearly, before the first and after the last they hold.  ``flexmpc
serve-twin --web-profile CSV`` applies one to the twin at every period
(:meth:`~flexmpc.plant.FlexurePrinterTwin.set_web_setpoints`).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexmpc import _io
from flexmpc.errors import InputError

__all__ = ["WebProfile", "WEB_PROFILE_COLUMNS", "MAX_WEB_PROFILE_ROWS"]

#: Columns of a web-profile CSV file.
WEB_PROFILE_COLUMNS = ("time_s", "web_speed_mm_per_s", "web_tension_N")
#: Most rows of a web-profile CSV file (a day at one row a second fits).
MAX_WEB_PROFILE_ROWS = 100_000


@dataclass(frozen=True)
class WebProfile:
    """Web speed and tension set points over time.

    Attributes
    ----------
    time_s : ndarray, shape (n,)
        Strictly increasing times, s (n >= 1).
    speed_mm_per_s : ndarray, shape (n,)
        Speed set points, mm/s, in [0, 100].
    tension_N : ndarray, shape (n,)
        Tension set points, N, in (0, 200].
    """
    time_s: np.ndarray
    speed_mm_per_s: np.ndarray
    tension_N: np.ndarray

    def __post_init__(self) -> None:
        t, v, f = (np.asarray(a, dtype=float).reshape(-1) for a in
                   (self.time_s, self.speed_mm_per_s, self.tension_N))
        if not (t.size >= 1 and t.shape == v.shape == f.shape):
            raise InputError(f"a web profile needs rows of {', '.join(WEB_PROFILE_COLUMNS)}")
        if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0) and t[0] >= 0):
            raise InputError("web profile time_s must be finite, >= 0 and strictly increasing")
        if not (np.all(np.isfinite(v)) and np.all((v >= 0) & (v <= 100))):
            raise InputError(f"web_speed_mm_per_s must be in [0, 100] mm/s, got {v.tolist()}")
        if not (np.all(np.isfinite(f)) and np.all((f > 0) & (f <= 200))):
            raise InputError(f"web_tension_N must be in (0, 200] N, got {f.tolist()}")
        for name, a in (("time_s", t), ("speed_mm_per_s", v), ("tension_N", f)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def at(self, t_s: float) -> tuple[float, float]:
        """The speed (mm/s) and tension (N) set points at ``t_s``."""
        return (float(np.interp(t_s, self.time_s, self.speed_mm_per_s)),
                float(np.interp(t_s, self.time_s, self.tension_N)))

    def apply(self, twin, t_s: float) -> None:
        """Set ``twin``'s web set points to the profile's at ``t_s``."""
        v, f = self.at(t_s)
        twin.set_web_setpoints(v, f)

    @classmethod
    def from_csv(cls, path: str | Path, option: str = "--web-profile") -> WebProfile:
        """Read a CSV with the header :data:`WEB_PROFILE_COLUMNS` (a regular file of at most
        :data:`flexmpc._io.MAX_WEB_PROFILE_BYTES` and :data:`MAX_WEB_PROFILE_ROWS` rows)."""
        p = Path(path)
        text = _io.read_text_bounded(p, max_bytes=_io.MAX_WEB_PROFILE_BYTES, what=option,
                                    kind="CSV")
        cols: list[list[float]] = [[] for _ in WEB_PROFILE_COLUMNS]
        try:
            reader = csv.reader(io.StringIO(text, newline=""))
            header = next(reader, [])
            where = [header.index(c) for c in WEB_PROFILE_COLUMNS]
            for n, row in enumerate(reader):
                if n >= MAX_WEB_PROFILE_ROWS:
                    raise InputError(f"{option} {str(p)!r} has more than {MAX_WEB_PROFILE_ROWS} "
                                     "rows")
                if not row:
                    continue
                for col, j in zip(cols, where, strict=True):
                    col.append(float(row[j]))
        except (IndexError, ValueError, TypeError, csv.Error) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(
                f"{option} {str(p)!r}: needs the columns {', '.join(WEB_PROFILE_COLUMNS)} with "
                f"numbers ({type(exc).__name__}: {exc})"
            ) from None
        try:
            return cls(*(np.array(c) for c in cols))
        except InputError as exc:
            raise InputError(f"{option} {str(p)!r}: {exc}") from None
