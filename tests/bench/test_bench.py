"""``flexmpc bench``: the keys of its JSON, the same problems for every method, converged
optima; never a timing threshold (the figures depend on the machine)."""

from __future__ import annotations

import ast
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from flexmpc.bench import METHODS, BenchConfig, format_table, format_table6, run_bench
from flexmpc.cli import main
from flexmpc.codegen import find_compiler
from flexmpc.errors import InputError

TINY = BenchConfig(periods=40, numpy_problems=2, twin_periods=20, closed_loop_s=0.2,
                   table6_problems=2, table6_quick=True, identify_samples=2000)

STAT_KEYS = {"median_us", "p99_us", "max_us", "cost_excess"}


@pytest.fixture(scope="module")
def result(small_ident):
    return run_bench(small_ident.model, TINY)


def test_json_has_the_issue_keys(result):
    for key in ("methods", "ipopt_over_numba", "twin_periods_per_s",
                "closed_loop_periods_per_s", "table6"):
        assert key in result
    assert set(result["methods"]) == set(METHODS) == {"numba", "numpy", "gauss_newton",
                                                      "gradient_descent", "ipopt", "c"}
    for name in ("numba", "numpy", "gauss_newton", "gradient_descent"):
        m = result["methods"][name]
        assert STAT_KEYS <= set(m)
        assert 0 < m["median_us"] <= m["p99_us"] <= m["max_us"]
    assert result["twin_periods_per_s"] > 0 and result["closed_loop_periods_per_s"] > 0
    json.dumps(result, allow_nan=False)


def test_ipopt_and_ratio(result):
    pytest.importorskip("casadi")
    ip = result["methods"]["ipopt"]
    assert STAT_KEYS <= set(ip)
    assert result["ipopt_over_numba"] == pytest.approx(
        ip["median_us"] / result["methods"]["numba"]["median_us"])


def test_a_solver_that_did_not_converge_is_marked_and_left_out_of_every_ratio(result):
    from flexmpc.bench import CONVERGED_COST_EXCESS, _speed_ratio

    for m in result["methods"].values():
        if m is not None:
            assert m["converged"] == (m["cost_excess"] <= CONVERGED_COST_EXCESS)
    methods = {k: (None if v is None else dict(v)) for k, v in result["methods"].items()}
    assert _speed_ratio(methods, "numpy", "numba") == pytest.approx(
        methods["numpy"]["median_us"] / methods["numba"]["median_us"])
    methods["numba"]["cost_excess"], methods["numba"]["converged"] = 8e7, False
    assert _speed_ratio(methods, "numpy", "numba") is None
    marked = format_table({**result, "methods": methods})
    assert "8.00e+07 (not converged)" in marked
    assert "left out of every ratio: numba" in marked


def test_the_controller_in_the_loop_is_reported_against_its_kernel(result):
    il, ratio = result["controller_in_loop_us"], result["controller_in_loop_over_kernel"]
    cpu = result["per_cpu_s"]
    assert il == pytest.approx(1e6 / cpu["closed_loop_periods"] - 1e6 / cpu["twin_periods"])
    assert ratio == pytest.approx(il / result["methods"]["numba"]["median_us"])
    assert "the kernel's median step" in format_table(result)


def test_default_is_gauss_newton_and_the_paper_gd_is_timed_beside_it(result):
    st = result["settings"]
    assert (st["controller"], st["solver"]) == ("adaptive", "gn")
    assert (st["gradient_descent_controller"], st["gradient_descent_iterations"]) == (
        "adaptive-gd", 100)
    ms = result["methods"]
    # the default step (its cost over two delays) and the Gauss-Newton kernel (cost (4)) each
    # reach the optimum of their own cost on the same problems
    from flexmpc.control.registry import default_config

    assert st["late_weight"] == default_config("adaptive").late_weight > 0
    assert ms["numba"]["cost_excess"] < 1e-9
    assert ms["gauss_newton"]["cost_excess"] < 1e-9
    assert ms["gradient_descent"]["n"] == ms["numba"]["n"] == TINY.periods
    assert result["closed_loop_gradient_descent_periods_per_s"] > 0


def test_numpy_reference_reaches_the_numba_cost(result):
    ms = result["methods"]
    assert ms["numpy"]["cost_excess"] < 1e-6
    assert ms["numpy"]["n"] == TINY.numpy_problems


def test_converged_solvers_reach_the_optimum_and_gd_is_not_below_it(result):
    ms = result["methods"]
    assert ms["gauss_newton"]["cost_excess"] < 1e-6
    assert ms["numba"]["cost_excess"] < 1e-6
    if ms["ipopt"] is not None:
        assert ms["ipopt"]["cost_excess"] < 1e-6
    for name in METHODS:
        if ms[name] is not None:
            assert ms[name]["cost_excess"] >= 0.0


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")
def test_c_step_meets_the_same_problems_as_numba(result):
    c, nb = result["methods"]["c"], result["methods"]["numba"]
    assert STAT_KEYS <= set(c)
    # the same problems, the same iterations: the same cost excess
    assert c["cost_excess"] == pytest.approx(nb["cost_excess"], rel=1e-6, abs=1e-12)
    assert c["cost_excess_max"] == pytest.approx(nb["cost_excess_max"], rel=1e-6, abs=1e-12)
    cg = result["c_gradient_descent"]
    assert 0 < cg["median_us"] <= cg["p99_us"] <= cg["max_us"]
    assert cg["n"] == c["n"] == TINY.periods


def test_table6_grid(result):
    t6 = result["table6"]
    cells = t6["cells"]
    assert (t6["solver"], t6["iterations"]) == ("gd", 100)
    assert all(c["M"] <= c["P"] for c in cells)
    assert {(c["M"], c["P"]) for c in cells} >= {(1, 1), (2, 7), (10, 20)}
    assert all(math.isfinite(c["median_us"]) and c["median_us"] > 0 for c in cells)
    assert next(c for c in cells if (c["M"], c["P"]) == (2, 7))["paper_ms"] == 4.22
    text = format_table6(result)
    assert text.splitlines()[0].startswith("| M \\ P | 1 | 2 | 5 | 7")
    assert "numba" in format_table(result)


def test_full_grid_has_every_cell_of_table_vi():
    from flexmpc.bench import _paper_table6

    paper = _paper_table6()
    assert len(paper) == sum(21 - m for m in range(1, 11)) == 155
    assert all(1 <= m <= p <= 20 and m <= 10 for m, p in paper)


def test_bad_config_is_refused():
    with pytest.raises(InputError, match="periods"):
        BenchConfig(periods=3)
    with pytest.raises(InputError, match="closed_loop_s"):
        BenchConfig(closed_loop_s=-1.0)


def test_bench_command_writes_json(small_model_file, tmp_path, monkeypatch):
    import flexmpc.bench as B

    path = small_model_file
    monkeypatch.setattr(B.BenchConfig, "quick", classmethod(lambda cls: TINY))
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--model", str(path), "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data["methods"]) == set(METHODS)
    assert data["command"].startswith("flexmpc bench --quick")
    assert main(["bench", "--json", str(tmp_path / "x.txt")]) == 2


ALLOC_SCRIPT = r"""
import numba as nb
import numpy as np
from numba.core.runtime import rtsys
from flexmpc.control import kernels as K


@nb.njit
def repeat(f, n, args):
    for _ in range(n):
        f(*args)
from flexmpc.narx import NarxWeights
rng = np.random.default_rng(0)
w = NarxWeights.random(rng)
p, m = 7, 2
ws = K.Workspace(w.hidden, 2, 2, p + 3, m)
wsp = K.Workspace(w.hidden, 2, 2, p, m)
yh, uh = rng.uniform(-1, 1, (2, 2)), rng.uniform(-1, 1, (2, 2))
uf, U = uh[:1].copy(), rng.uniform(-.5, .5, (m, 2))
t, wt, up = rng.uniform(-1, 1, (p, 2)), np.ones((p, 2)), uh[0].copy()
t_al = rng.uniform(-1, 1, (p + 3, 2))
lo, hi = -np.ones(2), np.ones(2)
b2s = w.b2 + 0.1 * np.ones((5, 2))
lagr = np.zeros((p + 3, 2))
x1, hid1 = rng.uniform(-1, 1, 8), np.zeros(w.hidden)
# edge 0.5: the random features reach 1, so the first-order extension runs too
a = (w.w1, w.b1, w.w2, w.b2, yh, uh, uf, 0, 0.5)
uh_late = np.ascontiguousarray(np.vstack([uh[1:], rng.uniform(-1, 1, (1, 2))]))
uf_late = np.vstack([uh[:1], uf])
tf_force, tf_sign, tf_eps = np.zeros((p, 2)), np.zeros((p, 2)), np.zeros((p, 2))
tf_band, tf_floor, tf_dforce = np.full(2, 0.01), np.full(2, 0.005), np.zeros(2 * m)
calls = {
    "rollout": (K.rollout, (*a, U, wsp.x, wsp.hid, wsp.dlt, wsp.ypred)),
    "cost_grad": (K.cost_grad, (*a, U, t, wt, 0.1, up, wsp.grad, wsp.x, wsp.hid, wsp.dlt,
                                     wsp.gy, wsp.ypred)),
    "jacobian": (K.jacobian, (*a, U, wsp.x, wsp.hid, wsp.dlt, wsp.ypred, wsp.sens, wsp.dx,
                              wsp.a)),
    "solve_gd": (K.solve_gd, (*a, U, t, wt, 0.1, up, lo, hi, 50, 0.05, 0.0, wsp.grad,
                                   wsp.x, wsp.hid, wsp.dlt, wsp.gy, wsp.ypred)),
    "solve_gd_armijo": (K.solve_gd_armijo, (*a, U, t, wt, 0.1, up, lo, hi, 30, 5.0, 0.0, 20,
                                                 1e-4, wsp.grad, wsp.trial, wsp.x, wsp.hid,
                                                 wsp.dlt, wsp.gy, wsp.ypred)),
    "solve_gn": (K.solve_gn, (*a, U, t, wt, 0.1, up, lo, hi, 10, 1e-3, 0.0, wsp.x,
                                   wsp.hid, wsp.dlt, wsp.ypred, wsp.sens, wsp.dx, wsp.a,
                                   wsp.jtj, wsp.jtj_d, wsp.jtr, wsp.step, wsp.trial)),
    "solve_gn_two_delays": (K.solve_gn_two_delays, (
        *a, U, t, wt, 0.1, up, lo, hi, 10, 1e-3, 0.0, wsp.x, wsp.hid, wsp.dlt, wsp.ypred, wsp.sens,
        wsp.dx, wsp.a, wsp.jtj, wsp.jtj_d, wsp.jtr, wsp.step, wsp.trial, uh_late, uf_late, 1, 0.5,
        wsp.x_late, wsp.hid_late, wsp.dlt_late, wsp.ypred_late, wsp.sens_late)),
    "true_force": (K.true_force, (wsp.ypred, yh[0], 0.6, tf_force)),
    "overshoot_directions": (K.overshoot_directions, (t, yh[0], 0.1, tf_band, tf_floor,
                                                      tf_sign, tf_eps)),
    "true_force_cost": (K.true_force_cost, (t, wt, wsp.ypred, yh[0], 0.6, 0.3, 10.0, tf_sign,
                                            tf_eps, tf_force)),
    "solve_gn_true_force": (K.solve_gn_true_force, (
        *a, U, t, wt, 0.1, up, lo, hi, 10, 1e-3, 0.0, wsp.x, wsp.hid, wsp.dlt, wsp.ypred, wsp.sens,
        wsp.dx, wsp.a, wsp.jtj, wsp.jtj_d, wsp.jtr, wsp.step, wsp.trial, uh_late, uf_late, 1, 0.5,
        wsp.x_late, wsp.hid_late, wsp.dlt_late, wsp.ypred_late, wsp.sens_late, 0.6, 0.3, 10.0,
        0.1, tf_band, tf_floor, tf_force, tf_sign, tf_eps, tf_dforce)),
    "solve_gd_al": (K.solve_gd_al, (*a, U, t_al, p, 0.1, up, lo, hi, 3, 20, 0.05, 10.0, 20,
                                         1e-4, lagr, ws.target_al, ws.weight_al, ws.grad,
                                         ws.trial, ws.x, ws.hid, ws.dlt, ws.gy, ws.ypred)),
    "solve_minmax_gd": (K.solve_minmax_gd, (w.w1, w.b1, w.w2, b2s, yh, uh, uf, 0, 0.5, U, t,
                                                 wt, 0.1, up, lo, hi, 20, 0.05, wsp.grad,
                                                 wsp.grad_best, wsp.trial, wsp.x, wsp.hid,
                                                 wsp.dlt, wsp.gy, wsp.ypred)),
    "online_weight_step": (K.online_weight_step, (w.w1.copy(), w.b1.copy(),
                                                       w.w2.copy(), w.b2.copy(), x1,
                                                       np.zeros(2), 0.01, hid1)),
    "step_flags": (K.step_flags, (np.array([0.5, 1.0]), lo, hi, x1, 1e-9, np.zeros(2))),
    "disturbance_update": (K.disturbance_update, (w.b2.copy(), np.zeros(2), np.eye(2),
                                                  np.eye(2), np.ones(2), np.zeros(2), 0.3, True,
                                                  np.array([1.0, 0.0]), w.b2.copy(),
                                                  np.full(2, 2.0), np.zeros(2))),
}
missing = sorted(set(K.__all__) - {"Workspace"} - set(calls))
print("missing", missing)
out = {}
for name, (f, args) in calls.items():
    repeat(f, 1, args)
    before = rtsys.get_allocation_stats().alloc
    repeat(f, 1, args)
    one = rtsys.get_allocation_stats().alloc - before
    before = rtsys.get_allocation_stats().alloc
    repeat(f, 21, args)
    out[name] = (rtsys.get_allocation_stats().alloc - before - one) // 20
print(out)
"""


@pytest.fixture(scope="module")
def kernel_calls(tmp_path_factory):
    """Every kernel called from native code in a fresh process with allocation statistics on
    and an empty numba cache directory: (the process, the cache directory)."""
    cache = tmp_path_factory.mktemp("numba_cache")
    env = dict(os.environ, NUMBA_NRT_STATS="1", NUMBA_CACHE_DIR=str(cache))
    proc = subprocess.run([sys.executable, "-c", ALLOC_SCRIPT], capture_output=True, text=True,
                          env=env, check=False, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc, cache


def test_every_kernel_allocates_nothing_per_call(kernel_calls):
    proc, _ = kernel_calls
    lines = proc.stdout.strip().splitlines()
    assert lines[-2] == "missing []", f"kernels without an allocation check: {lines[-2]}"
    allocs = ast.literal_eval(lines[-1])
    assert len(allocs) >= 9
    assert allocs == dict.fromkeys(allocs, 0), allocs


def test_every_kernel_leaves_its_compiled_code_in_the_cache(kernel_calls):
    """A kernel compiled with ``cache=True`` writes its index and machine code to the cache
    directory, so the next process loads it instead of compiling again."""
    from flexmpc.control import kernels as K

    _, cache = kernel_calls
    names = [n for n in K.__all__ if n != "Workspace"]
    missing = [n for n in names
               if not (list(cache.rglob(f"*.{n}-*.nbi")) and list(cache.rglob(f"*.{n}-*.nbc")))]
    assert not missing, f"kernels not cached: {missing}"


def test_ipopt_needs_casadi_and_says_so(monkeypatch, result):
    from flexmpc.bench import IpoptSolver

    assert result["machine"]["logical_cores"] >= 1
    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi now raises ImportError
    pb = {"y_hist": np.zeros((2, 2))}
    with pytest.raises(ImportError, match="flexmpc\\[bench\\]"):
        IpoptSolver(pb)
