"""Beyond the paper: robustness over plant variants, and the web-speed limit of ``adaptive``.

Each draw changes the default twin's flexure stiffness (+-20 %), stamp modulus (+-25 %), runout
(0-20 um) and web speed (1-10 mm/s), uniformly and independently; every controller of
``config.mc_controllers`` holds 12 N on it with the model identified on the nominal twin.  The
speed sweep runs ``adaptive`` on the nominal twin at each speed of
``config.speed_sweep_mm_per_s`` and reports the highest at which both ends stay within the
paper's 0.075 N.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from flexmpc.experiments.base import Context, outcome_value, run_module, task_error
from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.config import ReproduceConfig
from flexmpc.experiments.controllers import baseline_settings, controller_available
from flexmpc.experiments.paper import paper_values
from flexmpc.experiments.plants import twin_caption
from flexmpc.experiments.sweep import Task, TaskOutcome, task_seed

__all__ = ["KEY", "tasks", "assemble", "run", "draw_variant", "RANGES", "BOUND_N"]

KEY = "monte_carlo"
LEVEL_N = 12.0
BOUND_N = 0.075
SPEED_CONTROLLER = "adaptive"

#: Nominal value and relative (or absolute) range of each varied plant parameter.
RANGES: dict[str, dict[str, float]] = {
    "flexure_stiffness_N_per_mm": {"nominal": 10.0, "low": 8.0, "high": 12.0},
    "stamp_modulus_MPa": {"nominal": 1.5, "low": 1.125, "high": 1.875},
    "runout_um": {"nominal": 10.0, "low": 0.0, "high": 20.0},
    "web_speed_mm_per_s": {"nominal": 1.0, "low": 1.0, "high": 10.0},
}


def draw_variant(seed: int) -> dict[str, float]:
    """The plant parameters of one draw (uniform in :data:`RANGES`)."""
    rng = np.random.default_rng(seed)
    return {k: float(rng.uniform(r["low"], r["high"])) for k, r in RANGES.items()}


def tasks(config: ReproduceConfig, context: Context) -> list[Task]:
    """Draws x controllers (a draw's plant seed shared by its controllers), and the speeds."""
    ref = {"kind": "constant", "level_N": LEVEL_N, "duration_s": config.mc_duration_s}
    out = []
    for i in range(config.mc_draws):
        seed = task_seed(config.seed, f"monte_carlo/draw{i}")
        plant = draw_variant(seed)
        for ctrl in config.mc_controllers:
            if controller_available(ctrl):
                out.append(Task(f"monte_carlo/draw{i}/{ctrl}", closed_loop,
                                {"controller": ctrl, "model": context.spec, "reference": ref,
                                 "seed": seed, "plant": config.plant(plant),
                                 "skip_s": config.skip_s,
                                 "settings": baseline_settings(config, ctrl)},
                                cost_s=config.mc_duration_s * 0.3))
    if controller_available(SPEED_CONTROLLER):
        ref_s = {"kind": "constant", "level_N": LEVEL_N, "duration_s": config.speed_duration_s}
        for v in config.speed_sweep_mm_per_s:
            out.append(Task(f"monte_carlo/speed_{v:g}", closed_loop,
                            {"controller": SPEED_CONTROLLER, "model": context.spec,
                             "reference": ref_s, "seed": task_seed(config.seed, "monte_carlo/speed"),
                             "plant": config.plant({"web_speed_mm_per_s": float(v)}),
                             "skip_s": config.skip_s},
                            cost_s=config.speed_duration_s * 0.3))
    return out


def _stats(x: list[float]) -> dict[str, Any]:
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return {"n": 0}
    return {"n": int(a.size), "median_N": float(np.median(a)), "mean_N": float(a.mean()),
            "p90_N": float(np.percentile(a, 90)), "max_N": float(a.max()),
            "min_N": float(a.min()), "share_within_bound": float(np.mean(a <= BOUND_N))}


def assemble(config: ReproduceConfig, context: Context, outcomes: dict[str, TaskOutcome]
             ) -> dict[str, Any]:
    """RMSE distribution per controller (worse end of each draw) and the speed limit."""
    draws = []
    per_ctrl: dict[str, list[float]] = {c: [] for c in config.mc_controllers}
    failures: dict[str, list[str]] = {c: [] for c in config.mc_controllers}
    for i in range(config.mc_draws):
        seed = task_seed(config.seed, f"monte_carlo/draw{i}")
        row: dict[str, Any] = {"draw": i, "seed": seed, "plant": draw_variant(seed), "rmse_N": {}}
        for ctrl in config.mc_controllers:
            key = f"monte_carlo/draw{i}/{ctrl}"
            v = outcome_value(outcomes, key)
            if v is None or v.get("rmse_N") is None or v["rmse_N"][0] is None:
                if controller_available(ctrl):
                    failures[ctrl].append(f"draw {i}: {task_error(outcomes.get(key)) or v.get('diverged')}")
                row["rmse_N"][ctrl] = None
                continue
            row["rmse_N"][ctrl] = v["rmse_N"]
            per_ctrl[ctrl].append(max(v["rmse_N"]))
        draws.append(row)
    speeds = []
    for v in config.speed_sweep_mm_per_s:
        o = outcome_value(outcomes, f"monte_carlo/speed_{v:g}")
        ok = o is not None and o.get("rmse_N") is not None and o["rmse_N"][0] is not None
        speeds.append({"web_speed_mm_per_s": float(v),
                       "rmse_N": o["rmse_N"] if ok else None,
                       "within_bound": bool(ok and max(o["rmse_N"]) <= BOUND_N)})
    held = [s["web_speed_mm_per_s"] for s in speeds if s["within_bound"]]
    # the highest speed below which every tested speed holds the bound
    limit = None
    for s in speeds:
        if not s["within_bound"]:
            break
        limit = s["web_speed_mm_per_s"]
    return {
        "caption": twin_caption("RMSE over plant variants with the nominal model",
                                config.plant_variant, "constant 12 N"),
        "ranges": RANGES,
        "level_N": LEVEL_N,
        "duration_s": config.mc_duration_s,
        "bound_N": BOUND_N,
        "controllers": {c: {"available": controller_available(c), **_stats(per_ctrl[c]),
                            "worse_end_rmse_N": per_ctrl[c], "failures": failures[c]}
                        for c in config.mc_controllers},
        "draws": draws,
        "speed_sweep": {"controller": SPEED_CONTROLLER, "duration_s": config.speed_duration_s,
                        "runs": speeds,
                        "highest_speed_within_bound_mm_per_s": limit,
                        "speeds_within_bound_mm_per_s": held},
        "paper": {"note": "beyond the paper; the bound is its Fig. 12 RMSE bound",
                  "rmse_bound_N": paper_values()["fig12"]["rmse_range_N"][1],
                  "web_speed_mm_per_s": paper_values()["fig12"]["web_speed_mm_per_s"]},
    }


def run(config: ReproduceConfig, context: Context | None = None, runner: Any = None
        ) -> dict[str, Any]:
    """The Monte Carlo on its own."""
    return run_module(sys.modules[__name__], config, context, runner)
