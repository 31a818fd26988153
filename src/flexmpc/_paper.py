"""The paper's published values (``flexmpc/data/paper_values.json``), read once.

In the base so that every layer that sets its results beside the paper's (the reproduction,
the demo's report, the benchmark) reads them from the one file through the one function.
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from typing import Any

__all__ = ["PaperValues", "paper_values", "TABLE4_REFERENCES"]

PaperValues = dict[str, Any]

#: The references of the paper's Table IV and Figs. 9-11, in its order.
TABLE4_REFERENCES: tuple[str, ...] = ("step", "ramp", "sine")


@functools.lru_cache(maxsize=1)
def _paper_values_text() -> str:
    return resources.files("flexmpc.data").joinpath("paper_values.json").read_text("utf-8")


def paper_values() -> PaperValues:
    """The paper's published values with the citation (``flexmpc/data/paper_values.json``); a
    fresh copy on each call (the caller may change it)."""
    return json.loads(_paper_values_text())
