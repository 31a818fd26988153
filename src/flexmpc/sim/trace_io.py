"""Writing a closed-loop run to Parquet or CSV (atomically)."""

from __future__ import annotations

from pathlib import Path

from flexmpc._tables import write_frame
from flexmpc.sim.closed_loop import SimResult

__all__ = ["write_trace"]


def write_trace(result: SimResult, path: str | Path) -> None:
    """Write ``result.to_frame()`` to ``path`` (``.parquet`` or ``.csv``); nothing half-written."""
    write_frame(result.to_frame(), path, what="log file")
