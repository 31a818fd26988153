"""The dominant lag of the loop from data: a first-order lag fitted to the step response behind
the loop delay.

Method (docs/identification.md, "The chain from data"): with the loop delay ``d`` known
(:func:`~flexmpc.ident.delay.estimate_loop_delay`), the change of each reading is regressed on
the changes of both commands ``d .. d + n_fir - 1`` periods before it (a finite impulse
response; differencing removes the offset, the drift and the slow runout).  Its running sum is
the step response of each end to each command, ``s[j]`` at the reading ``d + j`` periods after
the step.  A first-order lag ``tau`` behind the delay shows ``K (1 - a^(j + 1))`` of a step
there, ``a = exp(-T / tau)``; ``a`` is fitted per end by least squares over both commands'
responses (the gains ``K`` in closed form), and ``tau = -T / ln(a)``.  On a loop whose slowest
time constant is a first-order element (the load-cell conditioning filter) this is that time
constant; the faster parts of the chain (stage, amplifier) only bend the first readings.

A lag below :data:`RESOLUTION_PERIODS` periods leaves less than ``exp(-3)`` (5 %) of a step to
the readings after the first, less than the stage's own sub-period ringing shows there: the
record then says only that the lag is shorter than that (``resolved`` false).  Data alone
cannot split the lag between the plant and the sensor: both act between the command and the
reading, and any split of one lag between them gives the same record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexmpc._validate import check_int, check_number
from flexmpc.errors import InputError

__all__ = ["DominantLag", "RESOLUTION_PERIODS", "estimate_dominant_lag", "lag_step_fraction"]

#: A lag under this many sample periods is reported as unresolved (see the module docstring).
RESOLUTION_PERIODS = 1.0 / 3.0
#: Default length of the impulse response regressed, periods.
DEFAULT_FIR_PERIODS = 25
_A_GRID = np.linspace(0.0, 0.995, 200)


@dataclass(frozen=True)
class DominantLag:
    """The dominant lag of a record, per end.

    Attributes
    ----------
    lag_s : tuple of float, length 2
        Fitted time constant of the inner and outer reading, s (below ``resolution_s`` it is
        not resolved).
    resolution_s : float
        The smallest lag the record's sampling resolves, s (``RESOLUTION_PERIODS`` periods).
    step_response : ndarray, shape (2, 2, n_fir)
        ``[end, command, j]``: the change of reading ``end`` ``d + j`` periods after a unit step
        of ``command``, N/V.
    fit_rms : tuple of float, length 2
        Root-mean-square misfit of the first-order lag to each end's step responses, relative
        to the largest gain of that end.
    """
    lag_s: tuple[float, float]
    resolution_s: float
    step_response: np.ndarray
    fit_rms: tuple[float, float]

    @property
    def resolved(self) -> tuple[bool, bool]:
        """Per end: is the lag at least ``resolution_s``."""
        return tuple(bool(v >= self.resolution_s) for v in self.lag_s)  # type: ignore[return-value]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``lag_s``, ``resolution_s``, ``resolved``, ``fit_rms``."""
        return {"lag_s": [float(v) for v in self.lag_s], "resolution_s": float(self.resolution_s),
                "resolved": list(self.resolved), "fit_rms": [float(v) for v in self.fit_rms]}


def lag_step_fraction(tau_s: float, period_s: float, n: int) -> np.ndarray:
    """Share of a step a first-order lag ``tau_s`` shows at the ``n`` readings from the first
    one that sees the step on, shape (n,): ``1 - exp(-(j + 1) T / tau)`` (0 lag: all ones)."""
    a = 0.0 if tau_s <= 0.0 else math.exp(-period_s / tau_s)
    return 1.0 - a ** np.arange(1, n + 1)


def _step_responses(u: np.ndarray, y: np.ndarray, delay: int, n_fir: int) -> np.ndarray:
    du, dy = np.diff(u, axis=0), np.diff(y, axis=0)
    m = du.shape[0]
    start = delay + n_fir - 1
    cols = [du[start - delay - j:m - delay - j] for j in range(n_fir)]  # (rows, 2) each
    X = np.column_stack([c[:, ch] for ch in range(2) for c in cols])  # [command][j]
    coef, *_ = np.linalg.lstsq(X, dy[start:], rcond=None)  # (2 n_fir, 2 ends)
    impulse = coef.T.reshape(2, 2, n_fir)  # [end, command, j]
    return np.cumsum(impulse, axis=2)


def _fit_pole(s: np.ndarray) -> tuple[float, float]:
    """``a`` of ``K_c (1 - a^(j+1))`` fitted to ``s`` (shape (2, n)), and the relative misfit."""
    n = s.shape[1]
    powers = np.arange(1, n + 1)

    def misfit(a: float) -> float:
        phi = 1.0 - a ** powers
        k = s @ phi / (phi @ phi)
        return float(np.sum((s - np.outer(k, phi)) ** 2))

    costs = np.array([misfit(a) for a in _A_GRID])
    i = int(np.argmin(costs))
    lo, hi = _A_GRID[max(i - 1, 0)], _A_GRID[min(i + 1, len(_A_GRID) - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(60):  # golden section between the grid neighbours
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        if misfit(x1) < misfit(x2):
            hi = x2
        else:
            lo = x1
    a = 0.5 * (lo + hi)
    scale = max(float(np.max(np.abs(s[:, -1]))), 1e-12)
    return a, math.sqrt(misfit(a) / s.size) / scale


def estimate_dominant_lag(u_V: np.ndarray, y_N: np.ndarray, *, loop_delay_periods: int,
                          period_s: float, n_fir: int = DEFAULT_FIR_PERIODS) -> DominantLag:
    """The dominant lag of each end's reading, from an excitation record.

    Parameters
    ----------
    u_V : ndarray, shape (n, 2)
        Commands, V (row ``k``: the command sent after reading ``k``).
    y_N : ndarray, shape (n, 2)
        Readings, N.
    loop_delay_periods : int
        The loop delay ``d`` (the first reading that shows command ``k`` is ``k + d``).
    period_s : float
        Sample period ``T``, s.
    n_fir : int
        Periods of step response regressed behind the delay (at least 4 lags of interest long).

    Returns
    -------
    DominantLag

    Raises
    ------
    InputError
        Naming the argument: shapes, a delay outside [1, 100], a period outside (0, 10] s,
        ``n_fir`` outside [4, 200], a record shorter than ``20 (d + n_fir)`` samples, or one
        whose commands do not move the readings.
    """
    d = check_int("loop_delay_periods", loop_delay_periods, 1, 100)
    T = check_number("period_s", period_s, 0.0, 10.0, low_open=True)
    n_fir = check_int("n_fir", n_fir, 4, 200)
    u = np.asarray(u_V, dtype=float)
    y = np.asarray(y_N, dtype=float)
    need = 20 * (d + n_fir)
    if u.ndim != 2 or u.shape[1:] != (2,) or u.shape != y.shape or u.shape[0] < need:
        raise InputError(f"u_V and y_N must be (n, 2) with n >= {need}, got {u.shape} and "
                         f"{y.shape}", param=("u_V", "y_N"))
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise InputError("u_V and y_N must be finite", param=("u_V", "y_N"))
    if np.linalg.matrix_rank(np.diff(u, axis=0)) < 2:
        raise InputError("u_V must move both commands independently to show the lag",
                         param="u_V")
    s = _step_responses(u, y, d, n_fir)
    lags, rms = [], []
    for end in range(2):
        if float(np.max(np.abs(s[end, :, -1]))) <= 0.0:
            raise InputError(f"the commands do not move reading {end} (no excitation)",
                             param="y_N")
        a, r = _fit_pole(s[end])
        lags.append(0.0 if a <= 0.0 else -T / math.log(a))
        rms.append(r)
    return DominantLag((lags[0], lags[1]), RESOLUTION_PERIODS * T, s, (rms[0], rms[1]))
