"""The loop delay from data: the first reading a command shows.

Loop delay ``d`` (docs/runtime.md): the first reading that shows command ``k`` is reading
``k + d``; in a record ``y[k]`` shows ``u[k - d]`` first.  :func:`estimate_loop_delay` regresses
the change of each reading on the changes of both commands ``1 .. max_delay + 2`` periods before
it (and on the two previous changes of the reading, the dynamics), and takes the first lag whose
coefficient stands far out of the noise (a t-statistic above ``t_threshold``) as ``d``.  A pure
delay's lags have coefficients of exactly zero, so their t-statistics are those of noise (about
1); the first lag that acts has hundreds on a pulse train.  It finds the whole loop's delay
(actuator and sensor I/O together); data alone cannot split a lag between the plant and the
sensor (docs/identification.md).
"""

from __future__ import annotations

import numpy as np

from flexmpc._validate import check_int, check_number
from flexmpc.errors import InputError

__all__ = ["estimate_loop_delay"]


def estimate_loop_delay(u_V: np.ndarray, y_N: np.ndarray, *, max_delay: int = 10,
                        t_threshold: float = 10.0) -> int:
    """The loop delay of a record, periods.

    Parameters
    ----------
    u_V : ndarray, shape (n, 2)
        Commands, V (row ``k``: the command sent after reading ``k``).
    y_N : ndarray, shape (n, 2)
        Readings, N.
    max_delay : int
        Largest delay looked for, periods.
    t_threshold : float
        A lag's coefficient acts when its t-statistic is above this.

    Returns
    -------
    int
        ``d >= 1``.

    Raises
    ------
    InputError
        When no lag up to ``max_delay`` acts (the commands do not move the readings: no
        excitation, or a longer delay).
    """
    check_int("max_delay", max_delay, 1, 100)
    check_number("t_threshold", t_threshold, 0.0, low_open=True)
    u = np.asarray(u_V, dtype=float)
    y = np.asarray(y_N, dtype=float)
    J = max_delay + 2
    if u.ndim != 2 or u.shape != y.shape or u.shape[0] < 20 * J:
        raise InputError(f"u_V and y_N must be (n, 2) with n >= {20 * J}, got {u.shape} and "
                         f"{y.shape}")
    du, dy = np.diff(u, axis=0), np.diff(y, axis=0)
    m = du.shape[0]
    start = J
    rows = m - start
    cols = [dy[start - 1:m - 1], dy[start - 2:m - 2]]  # (rows, 2) each
    for j in range(1, J + 1):
        cols.append(du[start - j:m - j])
    X = np.column_stack([c for block in cols for c in block.T])
    best: int | None = None
    for ch in range(y.shape[1]):
        target = dy[start:m, ch]
        coef, *_ = np.linalg.lstsq(X, target, rcond=None)
        resid = target - X @ coef
        dof = max(rows - X.shape[1], 1)
        sigma2 = float(resid @ resid) / dof
        cov_diag = np.diag(np.linalg.pinv(X.T @ X)) * sigma2
        se = np.sqrt(np.maximum(cov_diag, 1e-300))
        t = np.abs(coef) / se
        for j in range(1, J + 1):
            first = 4 + 2 * (j - 1)  # the two dy lags take columns 0..3
            if np.max(t[first:first + 2]) > t_threshold:
                best = j if best is None else min(best, j)
                break
    if best is None or best > max_delay:
        raise InputError(
            f"no command lag up to {max_delay} periods moves the readings (t-statistic above "
            f"{t_threshold}): the record is not excited, or its delay is longer")
    return best
