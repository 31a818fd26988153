"""Writing a table (a pandas DataFrame) to Parquet or CSV, atomically: one writer for the
identification datasets and the closed-loop traces."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flexmpc._io import atomic_path
from flexmpc.errors import InputError

__all__ = ["TABLE_SUFFIXES", "write_frame"]

#: The file kinds a table is written as.
TABLE_SUFFIXES = (".parquet", ".csv")


def write_frame(frame: Any, path: str | Path, *, what: str) -> Path:
    """Write ``frame`` (a pandas DataFrame) to ``path`` without its index; nothing half-written.

    Parameters
    ----------
    frame : pandas.DataFrame
    path : path ending in ``.parquet`` or ``.csv``
    what : str
        What the file is, for the message (``"dataset"``, ``"log file"``).

    Returns
    -------
    Path

    Raises
    ------
    InputError
        If ``path`` has another ending.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in TABLE_SUFFIXES:
        raise InputError(f"{what} {str(path)!r} must end in .parquet or .csv")
    with atomic_path(path, suffix=suffix) as tmp:
        if suffix == ".parquet":
            frame.to_parquet(tmp, index=False)
        else:
            frame.to_csv(tmp, index=False)
    return path
