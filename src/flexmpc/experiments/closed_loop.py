"""One closed-loop run on the twin, summarised as a JSON-ready record (a task of the sweep).

A plain function of JSON-ready arguments and a seed, so that it runs the same in this process
and in a dask worker.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from flexmpc.errors import InputError
from flexmpc.experiments.controllers import build_controller
from flexmpc.experiments.line_width import line_width_curve
from flexmpc.experiments.plants import PressureRecorder, make_plant
from flexmpc.experiments.records import round_list
from flexmpc.experiments.reference_specs import make_reference_from_spec
from flexmpc.sim import simulate_closed_loop
from flexmpc.sim.metrics import STEADY_STATE_WINDOW_S, summary

__all__ = ["closed_loop"]


def closed_loop(
    controller: str,
    model: Any,
    reference: dict[str, Any],
    *,
    seed: int,
    duration_s: float | None = None,
    plant: dict[str, Any] | None = None,
    settings: dict[str, Any] | None = None,
    skip_s: float = 0.0,
    trace_every_steps: int = 0,
    pressure_every_steps: int = 0,
    late_s: float = STEADY_STATE_WINDOW_S,
) -> dict[str, Any]:
    """One closed-loop run on the twin, summarised as a JSON-ready dict.

    Parameters
    ----------
    controller : str
        Registered controller name.
    model : NarxNet
        The identified model.
    reference : dict
        Reference spec (:func:`make_reference_from_spec`).
    seed : int
        Seed of the twin (noise, runout phases).
    duration_s : float, optional
        Simulated time, s (default: the reference's length).
    plant : dict, optional
        ``PlantParams`` keys changed from the nominal twin.
    settings : dict, optional
        The controller's ``[controller]`` settings.
    skip_s : float
        Start-up left out of the RMSEs, s.
    trace_every_steps : int
        Keep every this many samples of the trace (0: no trace).
    pressure_every_steps : int
        Record the pressure across the width every this many periods (0: not at all).
    late_s : float
        Length of the final window of the steady-state and input-travel figures, s.

    Returns
    -------
    dict
        The run's :func:`flexmpc.sim.metrics.summary` (``late_s`` its final window, with the
        twin's amplifier limits and, for ``line_width_deviation_um``, the width the nominal
        stamp prints at each force, :func:`~flexmpc.experiments.line_width.line_width_curve`),
        ``faults`` and ``wall_s``; the trace (``trace``: time_s,
        y_N, reference_N, u_V, true_force_N) and the pressure map (``pressure``: time_s,
        pressure_MPa) when asked for; ``diverged`` with the reason if the run stopped on a
        non-finite value.
    """
    t0 = time.perf_counter()
    twin = make_plant(plant, seed=seed)
    target: Any = PressureRecorder(twin, pressure_every_steps) if pressure_every_steps else twin
    ctrl = build_controller(controller, model, settings, plant=twin)
    ref = make_reference_from_spec(reference)
    try:
        res = simulate_closed_loop(target, ctrl, ref, duration_s, seed=seed)
    except (ValueError, ArithmeticError) as exc:
        if isinstance(exc, InputError) and "duration" in str(exc):
            raise
        return {
            "finite": False, "diverged": f"{type(exc).__name__}: {exc}",
            "rmse_N": [None, None], "rmse_mean_N": None, "faults": list(twin.faults),
            "wall_s": time.perf_counter() - t0,
        }
    out = summary(res, skip_s=skip_s, window_s=late_s, limits_V=twin.input_limits_V,
                  width_curve=line_width_curve())
    out["faults"] = list(twin.faults)
    out["wall_s"] = time.perf_counter() - t0
    if trace_every_steps:
        k = slice(None, None, int(trace_every_steps))
        out["trace"] = {
            "time_s": round_list(res.time_s[k], 4),
            "y_N": round_list(res.y_N[k]),
            "reference_N": round_list(res.reference_N[k]),
            "u_V": round_list(res.u_V[k]),
            "true_force_N": None if res.true_force_N is None else round_list(res.true_force_N[k]),
        }
    if pressure_every_steps:
        out["pressure"] = {
            "time_s": round_list(target.time_s, 4),
            "pressure_MPa": round_list(np.array(target.pressure_MPa), 6),
            "strip_positions_mm": round_list(twin.strip_positions_mm, 3),
            "contact_width_mm": twin.params.contact_width_mm,
            "web_speed_mm_per_s": twin.params.web_speed_mm_per_s,
        }
    return out
