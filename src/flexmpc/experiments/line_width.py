"""Table V's fit of the printed line width to the contact pressure, and the width a contact
force prints (the one place the width is modelled; ``docs/reproduce.md``, "Table V").

Pressure to line width::

    w = w0 + S (p - p0)

* ``w0 = 45 um``: the stamp's line width, printed at the nominal pressure ``p0``;
* ``p0``: the mean pressure across the width of the disturbance-free twin in static equilibrium
  with exactly 15 N at both ends (the paper prints its 45 um lines at 15 N);
* ``S = (45.31 - 45.02) um / 0.0082 MPa = 35.4 um/MPa``: the paper's inner/outer line-width
  difference under adaptive control (Table V) over its inner/outer pressure difference under
  the same control (Fig. 13);
* within a portion the lines also vary by ``sigma0 = 0.5 um`` for reasons other than pressure
  (ink, etching, imaging; the paper's Table V standard deviation).

Force to line width (:func:`line_width_curve`): ``w(F) = w0 + S (p(F) - p0)`` with ``p(F)`` the
mean pressure of that twin in static equilibrium with ``F`` at both ends -- the width the stamp
prints where the roller carries ``F``, what ``line_width_deviation_um`` of every comparison run
(:func:`flexmpc.sim.metrics.line_width_deviation_um`) reads.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from flexmpc.experiments.paper import paper_values
from flexmpc.plant import FlexurePrinterTwin, PlantParams

__all__ = ["FORCE_N", "CURVE_FORCES_N", "line_width_model", "nominal_pressure_MPa",
           "line_width_curve"]

#: The force the paper prints at (Table V), N per end.
FORCE_N = 15.0
#: Forces of :func:`line_width_curve`, N: 1-40 N by 1 N (every force of the experiments; a
#: force beyond them prints the width at the nearer end).
CURVE_FORCES_N: tuple[float, ...] = tuple(float(f) for f in range(1, 41))


def line_width_model() -> dict[str, float]:
    """Parameters of the pressure-to-line-width model, derived from the paper's values."""
    pv = paper_values()
    t5, f13 = pv["table5"], pv["fig13"]
    dw = t5["outer"]["mean_um"] - t5["inner"]["mean_um"]
    dp = f13["inner_outer_difference_MPa"]["adaptive"]
    return {
        "w0_um": float(t5["line_width_nominal_um"]),
        "sensitivity_um_per_MPa": float(dw / dp),
        "sigma0_um": float(t5["inner"]["std_um"]),
        "derivation": (
            f"S = ({t5['outer']['mean_um']} - {t5['inner']['mean_um']}) um / {dp} MPa "
            f"= {dw / dp:.1f} um/MPa (Table V over Fig. 13, both under adaptive control)"
        ),
    }


def nominal_pressure_MPa(force_N: float = FORCE_N, iterations: int = 12) -> dict[str, Any]:
    """Mean pressure of the disturbance-free twin in static equilibrium at ``force_N`` per end.

    The command is found by Newton's method on the static map (finite-difference gains).

    Returns
    -------
    dict
        ``p0_MPa``, ``command_V``, ``force_N`` (reached), ``profile_MPa`` (per strip).
    """
    twin = FlexurePrinterTwin(PlantParams(disturbances=False, loadcell_resolution_N=0.0), seed=0)
    target = np.array([force_N, force_N])

    def force(u: np.ndarray) -> np.ndarray:
        twin.reset(seed=0, u0_V=u)
        return twin.true_contact_force_N

    u = twin.initial_command_V.copy()
    for _ in range(iterations):
        f = force(u)
        if np.max(np.abs(f - target)) < 1e-6:
            break
        gain = np.empty((2, 2))
        for j in range(2):
            du = np.zeros(2)
            du[j] = 1e-3
            gain[:, j] = (force(u + du) - f) / 1e-3
        u = u + np.linalg.solve(gain, target - f)
    f = force(u)
    prof = twin.pressure_profile_MPa()
    return {"p0_MPa": float(prof.mean()), "command_V": u.tolist(), "force_N": f.tolist(),
            "profile_MPa": prof.tolist()}


@lru_cache(maxsize=1)
def line_width_curve() -> tuple[np.ndarray, np.ndarray]:
    """The line width each force of :data:`CURVE_FORCES_N` prints, by Table V's fit.

    Returns
    -------
    force_N : ndarray, shape (m,)
        Contact force per end, N, increasing.
    width_um : ndarray, shape (m,)
        ``w0 + S (p(F) - p0)``, µm (the module docstring); read-only, computed once per
        process (a second or so).
    """
    model = line_width_model()
    force = np.array(CURVE_FORCES_N)
    p = np.array([nominal_pressure_MPa(f)["p0_MPa"] for f in force])
    p0 = nominal_pressure_MPa(FORCE_N)["p0_MPa"]
    width = model["w0_um"] + model["sensitivity_um_per_MPa"] * (p - p0)
    force.setflags(write=False)
    width.setflags(write=False)
    return force, width
