"""The twin's small-signal static gain at an operating point: the one place it is measured."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from flexmpc.errors import InputError
from flexmpc.plant.params import PlantParams
from flexmpc.plant.twin import FlexurePrinterTwin

__all__ = ["DEFAULT_OPERATING_POINT_V", "small_signal_gain_N_per_V"]

#: The command the shipped gains are measured around, V (inner, outer): the twin's initial
#: command, about 13 N at each end.
DEFAULT_OPERATING_POINT_V = (4.75, 1.0)


def small_signal_gain_N_per_V(params: PlantParams | None = None, *,
                              u_V: Any = DEFAULT_OPERATING_POINT_V,
                              du_V: float = 0.05) -> np.ndarray:
    """Static gain matrix ``G[i, j] = dF_i / du_j`` of the twin's contact force around ``u_V``.

    Central finite differences of static equilibria (:meth:`FlexurePrinterTwin.reset` at the
    command ``u_V +- du_V`` on one end): currents settled, the stamp's over-stress relaxed, the
    ends at rest; the disturbances (runout, drift, noise) off, so the gain is that of the
    operating point alone, the same for every seed.  The load cells read the contact force
    plus a constant wrap load, so this is also the static gain of the reading.

    Parameters
    ----------
    params : PlantParams, optional
        The twin (default: the default twin).
    u_V : array_like, shape (2,)
        Operating point, V (inner, outer); ``u_V +- du_V`` must lie within the command limits.
    du_V : float
        Half-width of the differences, V (0 < du_V <= 1).

    Returns
    -------
    ndarray, shape (2, 2)
        Force ``i`` (inner, outer) per command ``j``, N/V.

    Raises
    ------
    InputError
        Naming the argument, for an operating point outside the limits, a bad ``du_V`` or an
        operating point without a static equilibrium (an end past its stop).
    """
    p = PlantParams() if params is None else params
    if not isinstance(p, PlantParams):
        raise InputError(f"params must be a PlantParams, got {type(params).__name__}",
                         param="params")
    if isinstance(du_V, bool) or not isinstance(du_V, (int, float)) \
            or not (np.isfinite(du_V) and 0.0 < du_V <= 1.0):
        raise InputError(f"du_V must be a voltage in (0, 1] V, got {du_V!r}", param="du_V")
    try:
        u0 = np.asarray(u_V, dtype=float)
    except (TypeError, ValueError):
        u0 = np.full(3, np.nan)
    low, high = np.asarray(p.command_min_V, float), np.asarray(p.command_max_V, float)
    if u0.shape != (2,) or not np.all(np.isfinite(u0)) or np.any(u0 - du_V < low) \
            or np.any(u0 + du_V > high):
        raise InputError(
            f"u_V must be two finite commands (inner, outer) with u_V +- du_V within the "
            f"command limits {list(zip(low.tolist(), high.tolist(), strict=True))} V, got {u_V!r}",
            param="u_V")
    twin = FlexurePrinterTwin(dataclasses.replace(p, disturbances=False), seed=0)
    gain = np.empty((2, 2))
    for j in range(2):
        step = np.zeros(2)
        step[j] = du_V
        forces = []
        for u in (u0 + step, u0 - step):
            try:
                twin.reset(seed=0, u0_V=u)
            except RuntimeError as exc:  # no static equilibrium there
                raise InputError(f"u_V {u0.tolist()!r} has no static equilibrium within "
                                 f"+-{du_V} V: {exc}", param="u_V") from None
            forces.append(twin.true_contact_force_N)
        gain[:, j] = (forces[0] - forces[1]) / (2.0 * du_V)
    return gain
