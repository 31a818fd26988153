"""Writing a closed-loop run to Parquet or CSV (atomically)."""

from __future__ import annotations

from pathlib import Path

from flexmpc._io import atomic_path
from flexmpc.errors import InputError
from flexmpc.sim.closed_loop import SimResult

__all__ = ["write_trace"]


def write_trace(result: SimResult, path: str | Path) -> None:
    """Write ``result.to_frame()`` to ``path`` (``.parquet`` or ``.csv``); nothing half-written."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise InputError(f"log file {str(path)!r} must end in .parquet or .csv")
    frame = result.to_frame()
    with atomic_path(path) as tmp:
        if suffix == ".parquet":
            frame.to_parquet(tmp, index=False)
        else:
            frame.to_csv(tmp, index=False)
