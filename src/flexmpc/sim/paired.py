"""The paired verdict: is controller A better than B on a metric, over paired twin seeds?

Both controllers run on the same twin seeds (the same noise and runout phases), so the seed's
share of a figure cancels in the paired difference ``d_i = b_i - a_i`` (for a metric where lower
is better; ``a_i - b_i`` where higher is). A is **better** when

- the mean of ``d`` exceeds :data:`SPREADS` (2) times its standard deviation (``ddof = 1``), and
- A is better in at least :data:`MIN_WIN_SHARE` (80 %) of the seeds (4 of 5);

**worse** by the same rule the other way round (``-d``), and **not distinguishable** otherwise,
or with fewer than 2 seeds (one seed shows no spread). The rule is symmetric: A is better than B
exactly when B is worse than A, never better both ways.

Pure noise (``d`` independent, zero-mean, normal) is called better in about 0.6 % of the
comparisons over 5 seeds and 3.7 % over 3 (:data:`NOISE_BETTER_RATE`, by simulation of 400,000
draws); a constant offset larger than the paired noise's spread is found.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexmpc.errors import InputError

__all__ = ["VERDICTS", "SPREADS", "MIN_WIN_SHARE", "NOISE_BETTER_RATE", "paired_verdict"]

#: The three verdicts, A against B.
VERDICTS: tuple[str, ...] = ("better", "not distinguishable", "worse")
#: "Better" needs a mean paired difference above this many of its standard deviations.
SPREADS = 2.0
#: ... and A better in at least this share of the seeds.
MIN_WIN_SHARE = 0.8
#: The share of pure-noise comparisons called "better", by the number of seeds (the module
#: docstring; tests/sim/test_paired.py holds the rule to them).
NOISE_BETTER_RATE: dict[int, float] = {3: 0.037, 5: 0.0057}


def _per_seed(name: str, values: Any) -> np.ndarray:
    try:
        x = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be one number per seed, got {values!r}",
                         param=name) from exc
    if x.ndim != 1 or x.size == 0 or not np.all(np.isfinite(x)):
        raise InputError(f"{name} must be a non-empty sequence of finite numbers, one per seed, "
                         f"got {values!r}", param=name)
    return x


def paired_verdict(a: Any, b: Any, *, lower_is_better: bool = True, spreads: float = SPREADS,
                   min_win_share: float = MIN_WIN_SHARE) -> dict[str, Any]:
    """Whether controller A is better than B on a metric over paired seeds (the module
    docstring's rule).

    Parameters
    ----------
    a, b : sequence of float, shape (n,)
        The metric of A and of B on the same seeds, in the same order (the same unit; finite).
    lower_is_better : bool
        Whether a lower value is the better one (an RMSE, an overshoot).
    spreads : float
        The mean difference must exceed this many standard deviations (positive).
    min_win_share : float
        Share of the seeds in which A must be better, in (0, 1].

    Returns
    -------
    dict
        ``verdict`` (one of :data:`VERDICTS`), ``n_seeds``, ``mean_difference`` and
        ``std_difference`` (of ``d``, A's advantage per seed, in the metric's unit; the standard
        deviation ``None`` with one seed), ``wins`` and ``losses`` (seeds where A is better,
        worse), JSON-ready.

    Raises
    ------
    InputError
        If ``a`` or ``b`` is not a non-empty sequence of finite numbers, their lengths differ, or
        ``spreads`` / ``min_win_share`` is out of range.
    """
    x, y = _per_seed("a", a), _per_seed("b", b)
    if x.size != y.size:
        raise InputError(f"a and b must hold one value per seed each, for the same seeds; got "
                         f"{x.size} and {y.size} values", param=("a", "b"))
    if not (isinstance(spreads, (int, float)) and math.isfinite(spreads) and spreads > 0):
        raise InputError(f"spreads must be a positive number, got {spreads!r}", param="spreads")
    if not (isinstance(min_win_share, (int, float)) and 0 < min_win_share <= 1):
        raise InputError(f"min_win_share must be in (0, 1], got {min_win_share!r}",
                         param="min_win_share")
    d = (y - x) if lower_is_better else (x - y)
    n = int(d.size)
    mean = float(np.mean(d))
    std = float(np.std(d, ddof=1)) if n > 1 else None
    wins, losses = int(np.count_nonzero(d > 0)), int(np.count_nonzero(d < 0))
    needed = min_win_share * n - 1e-9
    verdict = "not distinguishable"
    if std is not None:
        if mean > spreads * std and wins >= needed:
            verdict = "better"
        elif -mean > spreads * std and losses >= needed:
            verdict = "worse"
    return {"verdict": verdict, "n_seeds": n, "mean_difference": mean, "std_difference": std,
            "wins": wins, "losses": losses}
