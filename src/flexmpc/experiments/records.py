"""How results are written into ``results.json``: rounded traces and the record of a part
that could not run."""

from __future__ import annotations

from typing import Any

import numpy as np

from flexmpc._json import jsonable

__all__ = ["TRACE_DECIMALS", "round_list", "unavailable"]

#: Decimals kept for traces in ``results.json`` (0.1 mN, 10 uV): far below the load cell's
#: 30 mN resolution, and it keeps the file small.
TRACE_DECIMALS = 5


def round_list(a: Any, decimals: int = TRACE_DECIMALS) -> Any:
    """``a`` as nested lists of floats rounded to ``decimals`` (non-finite values become None)."""
    return jsonable(np.round(np.asarray(a, dtype=float), decimals))


def unavailable(reason: str) -> dict[str, Any]:
    """The record of a part that could not run (e.g. a controller not registered)."""
    return {"status": "unavailable", "reason": reason}
