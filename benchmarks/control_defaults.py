"""The measurements behind the defaults of ``adaptive`` (docs/control.md): prints JSON.

1. Gradient-descent convergence: optimisation problems recorded from a closed loop of
   ``adaptive-gd`` (the adaptive NN-MPC with the paper's gradient descent) on the twin (step and sine references); for each iteration count N and
   rate factor (times the model's automatic eta), the cost excess over a converged optimum.
2. Disturbance model and gain: RMSE and steady-state error at a constant 12 N on the nominal and
   on a mismatched twin (stiffer flexure, softer stamp).

Usage::

    python benchmarks/control_defaults.py --model m.npz [--duration-s 20] > defaults.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from flexmpc.control import kernels as K
from flexmpc.control.registry import make_controller
from flexmpc.ident import NarxNet
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.sim import make_reference, simulate_closed_loop
from flexmpc.sim.metrics import rmse_N, steady_state_error_N

MISMATCHED = dict(flexure_stiffness_N_per_mm=12.0, stamp_modulus_MPa=1.2)


def record_problems(model, n_keep: int = 300, seed: int = 0) -> tuple[list[dict], float]:
    problems = []
    eta = None
    for ref in ("step", "sine"):
        twin = FlexurePrinterTwin(seed=seed)
        ctrl = make_controller("adaptive-gd", model=model, input_limits_V=twin.input_limits_V)
        ctrl.record_problems = True
        eta = ctrl.eta
        reference = make_reference(ref)
        y = twin.reset(seed=seed)
        u0 = twin.initial_command_V
        ctrl.reset(np.tile(y, (4, 1)), np.tile(u0, (4, 1)))
        dt = twin.control_period_s
        for k in range(int(reference.duration_s / dt)):
            u = ctrl.step(y, reference.preview(k * dt, ctrl.preview_steps, dt))
            problems.append(ctrl.last_problem)
            y = twin.step(u)
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(problems), size=min(n_keep, len(problems)), replace=False)
    return [problems[i] for i in sorted(idx)], float(eta)


def _solve(pb: dict, n_iter: int, eta: float) -> float:
    U = pb.U0.copy()
    m, h = U.shape[0], pb.target.shape[0]
    ws = K.Workspace(pb.w1.shape[0], pb.y_hist.shape[0], pb.u_hist.shape[0], h, m)
    cost, _ = K.solve_gd(pb.w1, pb.b1, pb.w2, pb.b2, pb.y_hist, pb.u_hist,
                         pb.u_fix, pb.n_fix, pb.edge, U, pb.target, pb.weight, pb.lam,
                         pb.u_prev, pb.u_lo, pb.u_hi, n_iter, eta, 0.0, ws.grad, ws.x,
                         ws.hid, ws.dlt, ws.gy, ws.ypred)
    return float(cost)


def _solve_gn(pb: dict, n_iter: int) -> float:
    U = pb.U0.copy()
    m, h = U.shape[0], pb.target.shape[0]
    ws = K.Workspace(pb.w1.shape[0], pb.y_hist.shape[0], pb.u_hist.shape[0], h, m)
    cost, _ = K.solve_gn(pb.w1, pb.b1, pb.w2, pb.b2, pb.y_hist, pb.u_hist,
                         pb.u_fix, pb.n_fix, pb.edge, U, pb.target, pb.weight, pb.lam,
                         pb.u_prev, pb.u_lo, pb.u_hi, n_iter, 1e-3, 0.0, ws.x, ws.hid,
                         ws.dlt, ws.ypred, ws.sens, ws.dx, ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step,
                         ws.trial)
    return float(cost)


def convergence(model) -> dict:
    problems, eta = record_problems(model)
    best = np.array([min(_solve(pb, 20000, eta), _solve_gn(pb, 200)) for pb in problems])
    out: dict = {"eta_auto": eta, "n_problems": len(problems), "gd": {}, "gn": {}}
    for factor in (0.5, 1.0, 2.0, 4.0):
        for n in (1, 3, 10, 30, 100, 300):
            c = np.array([_solve(pb, n, factor * eta) for pb in problems])
            ex = (c - best) / np.maximum(best, 1e-12)
            out["gd"][f"eta_x{factor}_N{n}"] = {
                "mean_excess": float(np.mean(ex)), "p95_excess": float(np.percentile(ex, 95)),
                "max_excess": float(np.max(ex)),
            }
    for n in (1, 2, 3, 5, 10):
        c = np.array([_solve_gn(pb, n) for pb in problems])
        ex = (c - best) / np.maximum(best, 1e-12)
        out["gn"][f"N{n}"] = {"mean_excess": float(np.mean(ex)),
                              "p95_excess": float(np.percentile(ex, 95)),
                              "max_excess": float(np.max(ex))}
    return out


def closed_loop_sweep(model, duration_s: float) -> dict:
    plants = {"nominal": PlantParams(),
              "mismatched": dataclasses.replace(PlantParams(), **MISMATCHED)}
    variants = {"static": ("nnmpc", {})}
    for dm in ("output", "input"):
        for g in (0.03, 0.1, 0.3, 1.0):
            variants[f"{dm}_g{g}"] = ("adaptive-gd", {"disturbance_model": dm, "bias_gain": g})
    for n in (10, 30, 100):
        variants[f"input_g0.3_N{n}"] = ("adaptive-gd", {"iterations": n})
        variants[f"input_g0.3_N{n}_warm"] = ("adaptive-gd", {"iterations": n, "warm_start": True})
    variants["adaptive_gauss_newton"] = ("adaptive", {})
    out: dict = {}
    for pname, params in plants.items():
        out[pname] = {}
        for vname, (name, cfg) in variants.items():
            twin = FlexurePrinterTwin(params, seed=0)
            ctrl = make_controller(name, model=model, config=cfg, input_limits_V=twin.input_limits_V)
            t0 = time.perf_counter()
            res = simulate_closed_loop(twin, ctrl, make_reference("constant"), duration_s, seed=0,
                                       settle_s=1.0)
            out[pname][vname] = {
                "rmse_N": rmse_N(res).tolist(),
                "steady_state_error_N": steady_state_error_N(res).tolist(),
                "solve_time_median_us": float(np.median(res.solve_time_s) * 1e6),
                "wall_s": time.perf_counter() - t0,
            }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--duration-s", type=float, default=20.0)
    args = ap.parse_args()
    model = NarxNet.load(args.model)
    print(json.dumps({"convergence": convergence(model),
                      "closed_loop": closed_loop_sweep(model, args.duration_s)}, indent=1))


if __name__ == "__main__":
    main()
