"""A cell of a comparison over twin seeds: the runs of one controller on one reference, each on
its own seed (the same seeds for every controller), summarised as one record.

The cell keeps the keys of a run (its :func:`flexmpc.sim.metrics.summary`), so that
what reads one run reads a cell: every number and every list of numbers (a pair per end) is the
mean over the seeds (``None`` where a seed lacks it or it is not finite: a diverged run, an
overshoot without a step); ``spread`` holds their standard deviation over the seeds
(``ddof = 1``; ``None`` with one seed) and ``per_seed`` each seed's value, in the order of
``seeds``. ``status_counts`` are summed, ``finite`` holds if it holds on every seed, ``faults``
is the union, ``diverged`` lists each diverged seed's reason; a nested record of numbers
(``solve_time_us``) is the mean over the seeds, key by key; anything else is the first seed's.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["seed_cell", "per_seed_values"]


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: Any) -> bool:
    return _is_number(v) and math.isfinite(float(v))


def _mean_spread(values: list[Any]) -> tuple[float | None, float | None]:
    if not values or not all(_finite(v) for v in values):
        return None, None
    x = np.asarray(values, dtype=float)
    return float(np.mean(x)), (float(np.std(x, ddof=1)) if x.size > 1 else None)


def _numbers_or_lists(values: list[Any]) -> str | None:
    """``"number"`` or ``"list"`` (of one length, of numbers or None) where every value is one,
    else None."""
    if all(v is None or _is_number(v) for v in values) and any(_is_number(v) for v in values):
        return "number"
    if all(isinstance(v, list) for v in values) and len({len(v) for v in values}) == 1 and all(
            x is None or _is_number(x) for v in values for x in v):
        return "list"
    return None


def _merge(records: list[dict[str, Any]], spread: dict[str, Any] | None,
           per_seed: dict[str, Any] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    keys: list[str] = []
    for r in records:
        keys += [k for k in r if k not in keys]
    for key in keys:
        values = [r.get(key) for r in records]
        present = [v for v in values if v is not None]
        kind = _numbers_or_lists(values)
        if key == "status_counts" and all(isinstance(v, dict) for v in present):
            total: dict[str, int] = {}
            for v in present:
                for s, n in v.items():
                    total[s] = total.get(s, 0) + int(n)
            out[key] = total
        elif key == "faults":
            out[key] = sorted({f for v in present for f in v})
        elif key == "diverged":
            out[key] = [f"seed {i}: {v}" for i, v in enumerate(values) if v is not None]
        elif all(isinstance(v, bool) for v in values):
            out[key] = all(values)
        elif kind == "number":
            out[key], sd = _mean_spread(values)
            if spread is not None:
                spread[key], per_seed[key] = sd, values
        elif kind == "list":
            pairs = [_mean_spread([v[j] for v in values]) for j in range(len(values[0]))]
            out[key] = [m for m, _ in pairs]
            if spread is not None:
                spread[key], per_seed[key] = [s for _, s in pairs], values
        elif present and all(isinstance(v, dict) for v in present) and len(present) == len(values):
            out[key] = _merge(present, None, None)
        else:
            out[key] = present[0] if present else None
    return out


def seed_cell(runs: list[dict[str, Any]], seeds: list[int]) -> dict[str, Any]:
    """The cell of ``runs`` (one record per seed, each a run's summary) over
    ``seeds`` (the module docstring).

    Parameters
    ----------
    runs : list of dict, length n >= 1
        One run per seed, in the order of ``seeds``.
    seeds : list of int, length n
        The twin seeds the runs used.

    Returns
    -------
    dict
        The runs' keys (means over the seeds), ``seeds``, ``n_seeds``, ``spread`` and
        ``per_seed``.
    """
    if not runs or len(runs) != len(seeds):
        raise ValueError(f"one run per seed: got {len(runs)} runs for {len(seeds)} seeds")
    spread: dict[str, Any] = {}
    per_seed: dict[str, Any] = {}
    out = _merge(list(runs), spread, per_seed)
    out.update({"seeds": list(seeds), "n_seeds": len(seeds), "spread": spread,
                "per_seed": per_seed})
    return out


def per_seed_values(cell: dict[str, Any], key: str) -> list[float | None]:
    """Each seed's ``key`` of a cell, the pair of the two ends reduced to their mean (``None``
    where a seed lacks it); a record of one run without ``per_seed`` gives its one value."""
    values = (cell.get("per_seed") or {}).get(key, [cell.get(key)])
    out: list[float | None] = []
    for v in values:
        if isinstance(v, list):
            v = float(np.mean(v)) if v and all(_finite(x) for x in v) else None
        out.append(float(v) if _finite(v) else None)
    return out
