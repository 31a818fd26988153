"""Controller-step and twin speed, against peers, in one run (``flexmpc bench``).

All methods solve the same optimisation problems, recorded from a closed loop of the default
adaptive NN-MPC on the twin (a step reference): our compiled step (numba, the default solver and
settings: Gauss-Newton), its plain-numpy reference, the Gauss-Newton (Levenberg-Marquardt) kernel,
the paper's gradient descent (5)-(6) with ``N = 100`` (the ``adaptive-gd`` settings), CasADi +
IPOPT warm-started on the identical cost, and the exported C step of the default (compiled with
the system C compiler, replaying the same measurements and previews, so that it meets the same
problems).  Each reports the median, 99th percentile and maximum wall time per step
(``time.perf_counter_ns``, after a warm-up, garbage collection off) and the mean relative excess
of the cost it reaches over a converged optimum (the lowest cost any method, or a long
Gauss-Newton run, found on that problem).  Ratios are only meaningful within one run.
"""

from __future__ import annotations

import dataclasses
import gc
import os
import platform
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from flexmpc._paper import paper_values
from flexmpc._validate import check_int, check_number
from flexmpc.codegen import CompiledStep, find_compiler
from flexmpc.control import kernels as K
from flexmpc.control import kernels_ref as R
from flexmpc.control.problem import (
    ARMIJO_MAX_BACKTRACKS,
    ARMIJO_SUFFICIENT_DECREASE,
    GN_INITIAL_DAMPING,
    ProblemSnapshot,
)
from flexmpc.control.registry import make_controller
from flexmpc.ident import PAPER_RANGES_V, NarxConfig, identify_on_plant
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import StepReference, simulate_closed_loop

__all__ = [
    "BenchConfig",
    "Record",
    "METHODS",
    "run_bench",
    "record_problems",
    "time_numba",
    "time_numpy",
    "time_gauss_newton",
    "time_default",
    "time_ipopt",
    "time_c",
    "IpoptSolver",
    "converged_costs",
    "twin_periods_per_s",
    "closed_loop_periods_per_s",
    "table6",
    "machine_info",
    "format_table",
    "format_table6",
]

#: The compared methods, in the order of the table: ``numba``, ``numpy`` and ``c`` are the
#: default ``adaptive`` step (its solver and settings), ``gradient_descent`` the paper's.
METHODS = ("numba", "numpy", "gauss_newton", "gradient_descent", "ipopt", "c")

#: A method whose mean relative cost excess over the best converged optimum is above this has
#: not converged: it is marked in the table and left out of every speed ratio.
CONVERGED_COST_EXCESS = 1e-4

#: Gauss-Newton settings of ``adaptive`` and ``nnmpc-gn`` (iterations, tolerance), and the
#: initial Levenberg-Marquardt damping of the controller.
_GN_ITER, _GN_TOL, _GN_MU0 = 10, 1e-6, GN_INITIAL_DAMPING


@dataclass(frozen=True)
class BenchConfig:
    """Sizes of a benchmark run.

    Attributes
    ----------
    periods : int
        Closed-loop periods recorded on the twin; each is one problem for every method.
    numpy_problems : int
        Problems given to the (slow) numpy reference, evenly spread over the record.
    twin_periods : int
        Periods of the twin-only speed test.
    closed_loop_s : float
        Simulated seconds of the twin + adaptive NN-MPC speed test.
    table6_problems : int
        Problems per cell of the Table VI grid.
    table6_quick : bool
        The coarse grid (M in 1, 2, 5, 10; P in 1, 2, 5, 7, 10, 15, 20) instead of the full one.
    identify_samples : int
        Pulse-train samples of the model fitted when none is given.
    seed : int
    """

    # Declarations alike in shape to SupervisorConfig's fields (deliberate: data, not logic);
    # the ranges are checked below by flexmpc._validate.
    periods: int = 1000
    numpy_problems: int = 30
    twin_periods: int = 3000
    closed_loop_s: float = 5.0
    table6_problems: int = 40
    table6_quick: bool = False
    identify_samples: int = 8000
    seed: int = 0

    def __post_init__(self) -> None:
        for name, lo in (("periods", 20), ("numpy_problems", 1), ("twin_periods", 10),
                         ("table6_problems", 1), ("identify_samples", 2000)):
            check_int(name, getattr(self, name), lo)
        check_number("closed_loop_s", self.closed_loop_s, 0.0, low_open=True)

    @classmethod
    def quick(cls) -> BenchConfig:
        """A run of a few seconds: fewer problems and the coarse Table VI grid."""
        return cls(periods=300, numpy_problems=6, twin_periods=1000, closed_loop_s=2.0,
                   table6_problems=10, table6_quick=True, identify_samples=4000)


# ------------------------------------------------------------------------------------ helpers
def _stats_us(ns: np.ndarray) -> dict[str, float]:
    us = np.asarray(ns, dtype=float) / 1e3
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(np.max(us)), "n": int(us.size)}


class _NoGC:
    def __enter__(self) -> None:
        self._was = gc.isenabled()
        gc.collect()
        gc.disable()

    def __exit__(self, *exc: object) -> None:
        if self._was:
            gc.enable()


def machine_info() -> dict[str, Any]:
    """The machine and the versions the figures belong to."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info = {"cpu": cpu, "logical_cores": os.cpu_count(), "system": platform.platform(),
            "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__}
    try:
        info["load_average_1min"] = os.getloadavg()[0]
    except OSError:
        pass
    try:
        import casadi  # lazy: optional, slow-to-import dependency (flexmpc[bench])

        info["casadi"] = casadi.__version__
    except ImportError:
        info["casadi"] = None
    cc = find_compiler()
    info["c_compiler"] = None
    if cc is not None:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
        info["c_compiler"] = (proc.stdout.splitlines() or [cc])[0]
    return info


def _model(model: Any, config: BenchConfig):
    if model is not None:
        return model
    res = identify_on_plant(FlexurePrinterTwin(seed=config.seed),
                            n_samples=config.identify_samples, seed=config.seed,
                            config=NarxConfig(restarts=1, seed=config.seed), ranges_V=PAPER_RANGES_V)
    return res.model


@dataclass
class Record:
    """A recorded closed loop: per period the problem, the measurement and the previews."""

    problems: list[ProblemSnapshot]
    y_N: np.ndarray           # (n, 2)
    preview_N: np.ndarray     # (n, P, 2)
    preview20_N: np.ndarray   # (n, 20, 2)
    step_ns: np.ndarray       # (n,) whole NNMPC.step, Python
    eta: float
    u0_V: np.ndarray          # (2,) the twin's initial command (the controller's reset)


def record_problems(controller: Any, periods: int, *, seed: int = 0) -> Record:
    """Run ``controller`` (an :class:`~flexmpc.control.nnmpc.NNMPC`) on the twin and keep
    every period's optimisation problem.

    Parameters
    ----------
    controller : NNMPC
        Reset here; its ``record_problems`` flag is set for the run and restored.
    periods : int
        Control periods (10 ms each) of a 12 / 14 / 11 / 13 N step reference (2 s per level).
    seed : int
        Seed of the twin.

    Returns
    -------
    Record
    """
    twin = FlexurePrinterTwin(seed=seed)
    ref = StepReference(levels_N=(12.0, 14.0, 11.0, 13.0, 12.0), hold_s=2.0)
    dt = twin.control_period_s
    p = controller.preview_steps
    y = np.asarray(twin.reset(seed=seed), dtype=float)
    controller.reset(np.tile(y, (4, 1)), np.tile(twin.initial_command_V, (4, 1)))
    was = controller.record_problems
    controller.record_problems = True
    problems, ys, prev, prev20, ns = [], [], [], [], []
    try:
        with _NoGC():
            for k in range(periods):
                r20 = ref.preview(k * dt, max(20, p), dt)
                t0 = time.perf_counter_ns()
                u = controller.step(y, r20[:p])
                ns.append(time.perf_counter_ns() - t0)
                problems.append(controller.last_problem)
                ys.append(y.copy())
                prev.append(r20[:p].copy())
                prev20.append(r20[:20].copy())
                y = np.asarray(twin.step(u), dtype=float)
    finally:
        controller.record_problems = was
    return Record(problems, np.array(ys), np.array(prev), np.array(prev20),
                  np.array(ns, dtype=np.int64), float(controller.eta),
                  np.asarray(twin.initial_command_V, dtype=float).copy())


def _args(pb: ProblemSnapshot) -> tuple:
    return pb.model_args()


def _common(pb: ProblemSnapshot) -> tuple:
    return pb.cost_args()


# ------------------------------------------------------------------------------------ methods
#: The late scenario's buffers of :func:`~flexmpc.control.kernels.solve_gn_two_delays`.
_LATE_BUFFERS = ("x_late", "hid_late", "dlt_late", "ypred_late", "sens_late")
#: The Gauss-Newton kernel's buffers.
_GN_BUFFERS = ("x", "hid", "dlt", "ypred", "sens", "dx", "a", "jtj", "jtj_d", "jtr", "step",
               "trial")


def _time_kernel(problems: list[ProblemSnapshot], solve: Callable, settings: tuple,
                 buffers: tuple[str, ...], late_buffers: tuple[str, ...] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per-problem wall time (ns) and cost of the compiled solver ``solve``, called as
    ``solve(*model_args, U, *cost_args, *settings, *workspace buffers)`` (the buffers named by
    ``buffers``, attributes of :class:`~flexmpc.control.kernels.Workspace`; with
    ``late_buffers``, then each problem's late scenario (``ProblemSnapshot.late_args``) and
    those buffers), after a warm-up on the first 20 problems, garbage collection off."""
    pb0 = problems[0]
    ws = K.Workspace(pb0.w1.shape[0], pb0.y_hist.shape[0], pb0.u_hist.shape[0],
                     pb0.target.shape[0], pb0.U0.shape[0])
    tail = (*settings, *(getattr(ws, name) for name in buffers))
    late_tail = None if late_buffers is None else tuple(getattr(ws, n) for n in late_buffers)
    U = np.zeros_like(pb0.U0)
    ns = np.zeros(len(problems), dtype=np.int64)
    cost = np.zeros(len(problems))
    clock = time.perf_counter_ns
    for warm in (True, False):
        with _NoGC():
            for i, pb in enumerate(problems[:20] if warm else problems):
                U[:] = pb.U0
                a, c = _args(pb), _common(pb)
                if late_tail is not None:
                    c = (*c, *tail, *pb.late_args(), *late_tail)
                    t0 = clock()
                    cst, _ = solve(*a, U, *c)
                    t1 = clock()
                else:
                    t0 = clock()
                    cst, _ = solve(*a, U, *c, *tail)
                    t1 = clock()
                if not warm:
                    ns[i], cost[i] = t1 - t0, cst
    return ns, cost


def time_numba(problems: list[ProblemSnapshot], n_iter: int, eta: float, tol: float, *,
               line_search: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-problem wall time (ns) and cost of :func:`~flexmpc.control.kernels.solve_gd`, or
    with ``line_search`` of :func:`~flexmpc.control.kernels.solve_gd_armijo` (each step
    backtracked from ``eta``, as ``adaptive-gd`` solves)."""
    if line_search:
        return _time_kernel(problems, K.solve_gd_armijo,
                            (n_iter, eta, tol, ARMIJO_MAX_BACKTRACKS,
                             ARMIJO_SUFFICIENT_DECREASE),
                            ("grad", "trial", "x", "hid", "dlt", "gy", "ypred"))
    return _time_kernel(problems, K.solve_gd, (n_iter, eta, tol),
                        ("grad", "x", "hid", "dlt", "gy", "ypred"))


def time_numpy(problems: list[ProblemSnapshot], n_iter: int, eta: float, tol: float, *,
               solver: str = "gd", late: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-problem wall time (ns) and cost of the numpy reference: ``solve_gd_ref``, or with
    ``solver = "gn"`` ``solve_gn_ref`` (``eta`` unused; with ``late``, over each problem's
    two delays)."""
    ns = np.zeros(len(problems), dtype=np.int64)
    cost = np.zeros(len(problems))
    if solver == "gn":
        def run(pb, n):
            return R.solve_gn_ref(*_args(pb), pb.U0, *_common(pb), n, _GN_MU0, tol,
                                  late=pb.late_args() if late else None)
    else:
        def run(pb, n):
            return R.solve_gd_ref(*_args(pb), pb.U0, *_common(pb), n, eta, tol)
    run(problems[0], 2)
    with _NoGC():
        for i, pb in enumerate(problems):
            t0 = time.perf_counter_ns()
            _, cst, _ = run(pb, n_iter)
            ns[i] = time.perf_counter_ns() - t0
            cost[i] = cst
    return ns, cost


def time_gauss_newton(problems: list[ProblemSnapshot], n_iter: int = _GN_ITER, tol: float = _GN_TOL,
                      *, late: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-problem wall time (ns) and cost of :func:`~flexmpc.control.kernels.solve_gn`
    (default: the iterations and tolerance of ``adaptive`` and ``nnmpc-gn``) on cost (4), or
    with ``late`` of :func:`~flexmpc.control.kernels.solve_gn_two_delays` on each problem's
    two delays (``ProblemSnapshot.late_args``)."""
    if late:
        return _time_kernel(problems, K.solve_gn_two_delays, (n_iter, _GN_MU0, tol),
                            _GN_BUFFERS, _LATE_BUFFERS)
    return _time_kernel(problems, K.solve_gn, (n_iter, _GN_MU0, tol), _GN_BUFFERS)


def time_default(problems: list[ProblemSnapshot], config: Any, eta: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per-problem wall time (ns) and cost of the numba solver ``config`` (an
    :class:`~flexmpc.control.nnmpc.NNMPCConfig`) names, with its iterations, tolerance and
    late scenario."""
    if config.solver == "gn":
        return time_gauss_newton(problems, config.iterations, config.tolerance,
                                 late=config.late_weight > 0)
    return time_numba(problems, config.iterations, eta, config.tolerance)


def converged_costs(problems: list[ProblemSnapshot], n_iter: int = 60, *,
                    late: bool = False) -> np.ndarray:
    """Cost of each problem after a long Levenberg-Marquardt run (tolerance 0), on cost (4) or
    with ``late`` on its two delays."""
    _, cost = time_gauss_newton(problems, n_iter=n_iter, tol=0.0, late=late)
    return cost


class IpoptSolver:
    """CasADi + IPOPT on cost (4), built once with the problem data as parameters.

    The formulation is the kernels' (same features, inputs held after ``M``, same move
    penalty); the box on ``U`` is IPOPT's simple bounds.  Each :meth:`solve` starts from the
    previous solution shifted by one period (its last row repeated), clipped into the box,
    with the previous bound multipliers (``warm_start_init_point``).

    Parameters
    ----------
    pb : dict
        A recorded problem (sizes and weights are taken from it).
    tol : float
        IPOPT's ``tol``.
    """

    def __init__(self, pb: ProblemSnapshot, *, tol: float = 1e-8) -> None:
        try:
            import casadi as ca  # lazy: optional, slow-to-import dependency (flexmpc[bench])
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("the IPOPT comparison needs casadi: pip install 'flexmpc[bench]'"
                              ) from exc
        self.ca = ca
        n_y, n_u = pb.y_hist.shape[0], pb.u_hist.shape[0]
        h, m = pb.target.shape[0], pb.U0.shape[0]
        self.m, self.n_fix = m, int(pb.n_fix)
        U = ca.SX.sym("U", m, 2)
        yh = ca.SX.sym("yh", n_y, 2)
        uh = ca.SX.sym("uh", n_u, 2)
        uf = ca.SX.sym("uf", 1, 2)
        tg = ca.SX.sym("tg", h, 2)
        wt = ca.SX.sym("wt", h, 2)
        up = ca.SX.sym("up", 1, 2)
        b2 = ca.SX.sym("b2", 2, 1)
        lam = ca.SX.sym("lam")
        w1, b1, w2 = (ca.DM(getattr(pb, k)) for k in ("w1", "b1", "w2"))

        def u_at(i):
            if i < 0:
                return uh[-i - 1, :]
            if i < self.n_fix:
                return uf[0, :]
            return U[min(i - self.n_fix, m - 1), :]

        ys: list = []
        cost = 0
        for j in range(h):
            feats = []
            for lag in range(1, n_y + 1):
                idx = j - lag
                feats.append(ys[idx] if idx >= 0 else yh[-idx - 1, :])
            for lag in range(1, n_u + 1):
                feats.append(u_at(j + 1 - lag))
            x = ca.horzcat(*feats).T
            if np.isfinite(pb.edge):  # the first-order extension beyond the box (narx)
                xc = ca.fmin(ca.fmax(x, -pb.edge), pb.edge)
                t = ca.tanh(ca.mtimes(w1, xc) + b1)
                hid = t + (1 - t * t) * ca.mtimes(w1, x - xc)
            else:
                hid = ca.tanh(ca.mtimes(w1, x) + b1)
            y = (ca.mtimes(w2, hid) + b2).T
            ys.append(y)
            e = tg[j, :] - y
            cost += ca.sum2(wt[j, :] * e * e)
        prev = up
        for i in range(m):
            cost += lam * ca.sumsqr(U[i, :] - prev)
            prev = U[i, :]
        par = ca.vertcat(ca.vec(yh), ca.vec(uh), ca.vec(uf), ca.vec(tg), ca.vec(wt), ca.vec(up),
                         b2, lam)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.tol": tol, "ipopt.warm_start_init_point": "yes"}
        self.solver = ca.nlpsol("nnmpc", "ipopt", {"x": ca.vec(U), "p": par, "f": cost}, opts)
        self._x = None
        self._lam_x = None

    def _par(self, pb: ProblemSnapshot) -> np.ndarray:
        f = lambda a: np.asarray(a, dtype=float).T.ravel()  # noqa: E731 - casadi's column order
        return np.concatenate([f(pb.y_hist), f(pb.u_hist), f(pb.u_fix[:1]),
                               f(pb.target), f(pb.weight), f(pb.u_prev[None, :]),
                               np.asarray(pb.b2, dtype=float), [float(pb.lam)]])

    def solve(self, pb: ProblemSnapshot) -> tuple[int, float, np.ndarray]:
        """Solve ``pb``; returns (wall time ns, cost, U (M, 2))."""
        m = self.m
        lo, hi = np.repeat(pb.u_lo, m), np.repeat(pb.u_hi, m)
        if self._x is None:
            x0 = pb.U0.T.ravel()
            kw: dict = {}
        else:
            prevU = self._x.reshape(2, m).T
            x0 = np.clip(np.vstack([prevU[1:], prevU[-1:]]), pb.u_lo, pb.u_hi).T.ravel()
            kw = {"lam_x0": self._lam_x}
        p = self._par(pb)
        t0 = time.perf_counter_ns()
        sol = self.solver(x0=x0, p=p, lbx=lo, ubx=hi, **kw)
        t1 = time.perf_counter_ns()
        self._x = np.asarray(sol["x"], dtype=float).ravel()
        self._lam_x = np.asarray(sol["lam_x"], dtype=float).ravel()
        return t1 - t0, float(sol["f"]), self._x.reshape(2, m).T.copy()


def time_ipopt(problems: list[ProblemSnapshot]) -> tuple[np.ndarray, np.ndarray]:
    """Per-problem wall time (ns) and cost of CasADi + IPOPT, in the record's order."""
    warm = IpoptSolver(problems[0])
    for pb in problems[:10]:
        warm.solve(pb)
    solver = IpoptSolver(problems[0])
    ns = np.zeros(len(problems), dtype=np.int64)
    cost = np.zeros(len(problems))
    with _NoGC():
        for i, pb in enumerate(problems):
            ns[i], cost[i], _ = solver.solve(pb)
    return ns, cost


def time_c(controller: Any, record: Record) -> tuple[np.ndarray, np.ndarray]:
    """Per-step wall time (ns, inside C) and cost of the exported C step replaying ``record``.

    The C controller starts as the recorded one did and reads the same measurements and
    previews, so its problems are the recorded ones.
    """
    cstep = CompiledStep(controller)
    y0 = record.y_N[0]
    for _ in range(2):  # warm-up, then the timed replay from the same start
        cstep.reset(np.tile(y0, (4, 1)), np.tile(record.u0_V, (4, 1)))
        _, cost, ns = cstep.replay(record.y_N, record.preview_N)
    return ns, cost


def twin_periods_per_s(periods: int, *, seed: int = 0) -> tuple[float, float]:
    """Periods of the twin alone per second of wall time, and per second of this thread's CPU
    time (a command held near equilibrium)."""
    twin = FlexurePrinterTwin(seed=seed)
    twin.reset(seed=seed)
    u = np.asarray(twin.initial_command_V, dtype=float)
    for _ in range(50):
        twin.step(u)
    with _NoGC():
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        for _ in range(periods):
            twin.step(u)
        t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
    return periods / ((t1 - t0) * 1e-9), periods / (max(c1 - c0, 1) * 1e-9)


def closed_loop_periods_per_s(model: Any, duration_s: float, *, seed: int = 0,
                              controller: str = "adaptive") -> tuple[float, float]:
    """Periods per second of wall time, and per second of this thread's CPU time, of
    ``simulate_closed_loop`` with the twin and an NN-MPC (default: ``adaptive`` with its
    default settings; step reference).  On a machine shared with other work the CPU-time
    figure is the one that does not depend on the others' load."""
    ref = StepReference(levels_N=(12.0, 14.0, 11.0, 13.0, 12.0), hold_s=2.0)
    twin = FlexurePrinterTwin(seed=seed)
    ctrl = make_controller(controller, model=model, input_limits_V=twin.input_limits_V)
    simulate_closed_loop(twin, ctrl, ref, 0.2, seed=seed)  # warm-up
    with _NoGC():
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        res = simulate_closed_loop(twin, ctrl, ref, duration_s, seed=seed)
        t1, c1 = time.perf_counter_ns(), time.thread_time_ns()
    n = res.time_s.size
    return n / ((t1 - t0) * 1e-9), n / (max(c1 - c0, 1) * 1e-9)


def _paper_table6() -> dict[tuple[int, int], float]:
    rows = paper_values()["table6"]["rows_from_P_equals_M_ms"]
    out = {}
    for m_text, vals in rows.items():
        m = int(m_text)
        for k, v in enumerate(vals):
            out[(m, m + k)] = float(v)
    return out


def table6(record: Record, weights: Any, n_problems: int, n_iter: int, eta: float, *,
           quick: bool = False) -> dict[str, Any]:
    """Median step time of the numba gradient-descent solver over the grid of Table VI (M 1-10,
    P 1-20): the paper's optimiser, as the paper timed it.

    The problems are the recorded ones with the reference preview cut to ``P`` rows and the
    plan to ``M`` rows (Algorithm 1's start); ``N`` and ``eta`` are those of ``adaptive-gd``.
    Each cell is timed in three passes and reports the pass with the lowest median.
    """
    ms = (1, 2, 5, 10) if quick else tuple(range(1, 11))
    ps = (1, 2, 5, 7, 10, 15, 20) if quick else tuple(range(1, 21))
    paper = _paper_table6()
    step = max(1, len(record.problems) // n_problems)
    base = record.problems[::step][:n_problems]
    idx = list(range(0, len(record.problems), step))[:n_problems]
    cells = []
    for m in ms:
        for p in ps:
            if m > p:
                continue
            probs = []
            for pb, k in zip(base, idx, strict=True):
                target = weights.scale_y(record.preview20_N[k, :p])
                probs.append(replace_problem(pb, target=np.ascontiguousarray(target),
                                             weight=np.ones((p, 2)),
                                             U0=np.tile(pb.u_prev, (m, 1))))
            # three passes, the one with the lowest median: a cell takes milliseconds, so one
            # burst of other work on a shared machine can cover a whole pass
            runs = [_stats_us(time_numba(probs, n_iter, eta, 0.0)[0]) for _ in range(3)]
            best = min(runs, key=lambda r: r["median_us"])
            cell = {"M": m, "P": p, **{k: v for k, v in best.items() if k != "n"}}
            if (m, p) in paper:
                cell["paper_ms"] = paper[(m, p)]
            cells.append(cell)
    return {"solver": "gd", "iterations": n_iter, "problems_per_cell": len(base), "hidden": weights.hidden,
            "grid": "coarse" if quick else "full", "cells": cells}


def replace_problem(pb: ProblemSnapshot, **changes: Any) -> ProblemSnapshot:
    """A copy of a recorded problem with some entries replaced."""
    return dataclasses.replace(pb, **changes)


# ---------------------------------------------------------------------------------- the run
def run_bench(model: Any = None, config: BenchConfig | None = None, *,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run every comparison once and return the results (the JSON of ``flexmpc bench``).

    Parameters
    ----------
    model : NarxNet or NarxWeights, optional
        The identified network; default: fitted here on the twin
        (``config.identify_samples`` pulse-train samples, one LM restart).
    config : BenchConfig, optional
    progress : callable, optional
        Called with a short line as each stage starts.

    Returns
    -------
    dict
        ``methods`` (``numba``, ``numpy``, ``c``: the default ``adaptive`` step, its numpy
        reference and its export; ``gauss_newton``: the Gauss-Newton kernel;
        ``gradient_descent``: the paper's gradient descent, ``N = 100``, numba; ``ipopt``;
        each ``median_us``, ``p99_us``, ``max_us``, ``cost_excess``, or ``None`` with a reason
        in ``skipped`` when its tool is missing), ``ipopt_over_numba``,
        ``twin_periods_per_s``, ``closed_loop_periods_per_s``, ``table6``, and the context
        (``machine``, ``settings``, ``controller_step``, ``per_cpu_s``,
        ``ipopt_over_gradient_descent``, ``closed_loop_gradient_descent_periods_per_s`` (the
        closed loop with ``adaptive-gd``), and ``c_gradient_descent``: the exported C step of
        ``adaptive-gd`` replaying the same measurements and previews — its own problems, as its
        commands differ slightly).
    """
    cfg = config or BenchConfig()
    say = progress or (lambda _msg: None)
    say("model")
    model = _model(model, cfg)
    twin = FlexurePrinterTwin(seed=cfg.seed)
    ctrl = make_controller("adaptive", model=model, input_limits_V=twin.input_limits_V)
    gd_ctrl = make_controller("adaptive-gd", model=model, input_limits_V=twin.input_limits_V)
    c, gd = ctrl.config, gd_ctrl.config
    say(f"recording {cfg.periods} closed-loop periods")
    record_problems(ctrl, min(50, cfg.periods), seed=cfg.seed)  # compile and warm up
    rec = record_problems(ctrl, cfg.periods, seed=cfg.seed)
    w = ctrl.weights
    probs = rec.problems
    eta_gd = float(gd_ctrl.eta)

    results: dict[str, Any] = {}
    costs: dict[str, np.ndarray] = {}
    index: dict[str, np.ndarray] = {}
    skipped: dict[str, str] = {}
    all_idx = np.arange(len(probs))

    say(f"numba ({c.solver})")
    ns, cost = time_default(probs, c, rec.eta)
    results["numba"], costs["numba"], index["numba"] = _stats_us(ns), cost, all_idx
    say("numpy reference")
    sub = np.unique(np.linspace(0, len(probs) - 1, cfg.numpy_problems).astype(int))
    late = c.solver == "gn" and c.late_weight > 0
    ns, cost = time_numpy([probs[i] for i in sub], c.iterations, rec.eta, c.tolerance,
                          solver=c.solver, late=late)
    results["numpy"], costs["numpy"], index["numpy"] = _stats_us(ns), cost, sub
    say("gauss-newton")
    ns, cost = time_gauss_newton(probs)
    results["gauss_newton"], costs["gauss_newton"], index["gauss_newton"] = (
        _stats_us(ns), cost, all_idx)
    say(f"gradient descent (N = {gd.iterations})")
    # adaptive-gd's own solver: its eta is where the line search starts (above the
    # worst-case stable step), so without the search it would not converge
    ns, cost = time_numba(probs, gd.iterations, eta_gd, gd.tolerance,
                          line_search=gd.line_search)
    results["gradient_descent"], costs["gradient_descent"], index["gradient_descent"] = (
        _stats_us(ns), cost, all_idx)
    say("casadi + ipopt")
    try:
        ns, cost = time_ipopt(probs)
        results["ipopt"], costs["ipopt"], index["ipopt"] = _stats_us(ns), cost, all_idx
    except ImportError as exc:
        skipped["ipopt"] = str(exc)
    say("exported C step")
    try:
        if find_compiler() is None:
            raise RuntimeError("no C compiler found (set CC or install cc)")
        ns, cost = time_c(ctrl, rec)
        results["c"], costs["c"], index["c"] = _stats_us(ns), cost, all_idx
    except RuntimeError as exc:
        skipped["c"] = str(exc).splitlines()[0]

    say("exported C step, gradient descent")
    c_gd = None
    if "c" in results:
        ns, _ = time_c(gd_ctrl, rec)
        c_gd = dict(_stats_us(ns))
    say("converged optima")
    # the default (numba, its numpy reference, its C) solves its own cost (with its late
    # scenario); the others solve cost (4): each is measured against the optimum of its cost
    default_rows = ("numba", "numpy", "c")
    best_of = {"plain": converged_costs(probs),
               "default": converged_costs(probs, late=late) if late else None}
    best_of["default"] = best_of["plain"] if best_of["default"] is None else best_of["default"]
    group = {name: "default" if name in default_rows else "plain" for name in costs}
    for name in costs:
        b = best_of[group[name]]
        b[index[name]] = np.minimum(b[index[name]], costs[name])
    methods: dict[str, Any] = {}
    for name in METHODS:
        if name not in results:
            methods[name] = None
            continue
        best = best_of[group[name]]
        ex = (costs[name] - best[index[name]]) / np.maximum(best[index[name]], 1e-12)
        methods[name] = {**results[name], "cost_excess": float(np.mean(ex)),
                         "cost_excess_max": float(np.max(ex))}

    say("twin and closed loop")
    twin_rate, twin_cpu = twin_periods_per_s(cfg.twin_periods, seed=cfg.seed)
    loop_rate, loop_cpu = closed_loop_periods_per_s(model, cfg.closed_loop_s, seed=cfg.seed)
    loop_rate_gd, loop_cpu_gd = closed_loop_periods_per_s(
        model, cfg.closed_loop_s, seed=cfg.seed, controller="adaptive-gd")
    say("table VI grid")
    t6 = table6(rec, w, cfg.table6_problems, gd.iterations, eta_gd, quick=cfg.table6_quick)

    for m in methods.values():
        if m is not None:
            m["converged"] = bool(m["cost_excess"] <= CONVERGED_COST_EXCESS)
    ratio = _speed_ratio(methods, "ipopt", "numba")
    ratio_gd = _speed_ratio(methods, "ipopt", "gradient_descent")
    # the controller's cost per period in the loop: the closed loop's period less the twin's
    # (per CPU second, which the others' load does not change), against the kernel's step
    in_loop_us = 1e6 / loop_cpu - 1e6 / twin_cpu
    out: dict[str, Any] = {
        "methods": methods,
        "ipopt_over_numba": ratio,
        "twin_periods_per_s": twin_rate,
        "closed_loop_periods_per_s": loop_rate,
        "table6": t6,
        "ipopt_over_gradient_descent": ratio_gd,
        "closed_loop_gradient_descent_periods_per_s": loop_rate_gd,
        "c_gradient_descent": c_gd,
        "per_cpu_s": {"twin_periods": twin_cpu, "closed_loop_periods": loop_cpu,
                      "closed_loop_gradient_descent_periods": loop_cpu_gd},
        "controller_step": dict(_stats_us(rec.step_ns)),
        "controller_in_loop_us": in_loop_us,
        "controller_in_loop_over_kernel": in_loop_us / methods["numba"]["median_us"],
        "converged_cost_excess": CONVERGED_COST_EXCESS,
        "settings": {
            "controller": "adaptive", "solver": c.solver, "iterations": c.iterations,
            "tolerance": c.tolerance, "late_weight": c.late_weight,
            "move_weight": c.move_weight,
            "prediction_horizon_steps": c.prediction_horizon_steps,
            "control_horizon_steps": c.control_horizon_steps,
            "gradient_descent_controller": "adaptive-gd",
            "gradient_descent_iterations": gd.iterations, "learning_rate": eta_gd,
            "hidden": w.hidden, "n_y": w.n_y, "n_u": w.n_u, "problems": len(probs),
            "numpy_problems": int(sub.size), "gauss_newton_iterations": _GN_ITER,
            "gauss_newton_tolerance": _GN_TOL, "seed": cfg.seed,
        },
        "machine": machine_info(),
    }
    if skipped:
        out["skipped"] = skipped
    out["ipopt_over_c"] = _speed_ratio(methods, "ipopt", "c")
    return out


def _speed_ratio(methods: dict[str, Any], slow: str, fast: str) -> float | None:
    """``slow``'s median step over ``fast``'s; ``None`` where either is missing or did not
    converge (a faster step to a worse plan is no speed-up)."""
    a, b = methods.get(slow), methods.get(fast)
    if a is None or b is None or not (a["converged"] and b["converged"]):
        return None
    return a["median_us"] / b["median_us"]


def format_table(result: dict[str, Any]) -> str:
    """The benchmark as a plain-text (Markdown) table."""
    lines = ["| method | median µs | p99 µs | max µs | cost excess (mean) |",
             "|---|---:|---:|---:|---:|"]
    st = result.get("settings", {})
    solver = {"gn": "Gauss-Newton", "gd": "GD"}.get(st.get("solver"), st.get("solver", ""))
    default = f"{solver}, N ≤ {st.get('iterations', '')}" if st.get("solver") == "gn" else (
        f"{solver}, N = {st.get('iterations', '')}")
    labels = {"numba": f"numba, default `adaptive` ({default})",
              "numpy": "numpy reference of the default",
              "gauss_newton": "Gauss-Newton kernel (numba)",
              "gradient_descent": "gradient descent, N = "
                                  f"{st.get('gradient_descent_iterations', '')}, "
                                  "`adaptive-gd`'s line search (numba)",
              "ipopt": "CasADi + IPOPT", "c": "exported C step of the default"}
    for name in METHODS:
        m = result["methods"].get(name)
        label = labels[name]
        if m is None:
            why = result.get("skipped", {}).get(name, "skipped")
            lines.append(f"| {label} | – | – | – | {why} |")
            continue
        mark = "" if m.get("converged", True) else " (not converged)"
        lines.append(f"| {label} | {m['median_us']:.1f} | {m['p99_us']:.1f} | "
                     f"{m['max_us']:.1f} | {m['cost_excess']:.2e}{mark} |")
    out = "\n".join(lines)
    r = result.get("ipopt_over_numba")
    extra = []
    if r is not None:
        extra.append(f"IPOPT / numba default (medians): {r:.1f}x")
    rg = result.get("ipopt_over_gradient_descent")
    if rg is not None:
        extra.append(f"IPOPT / gradient descent (medians): {rg:.1f}x")
    cg = result.get("c_gradient_descent")
    if cg:
        extra.append(f"exported C step with gradient descent (adaptive-gd), the same "
                     f"measurements: median {cg['median_us']:.1f} µs, p99 {cg['p99_us']:.1f} µs")
    cpu = result.get("per_cpu_s", {})

    def rate(wall: float, key: str) -> str:
        text = f"{wall:,.0f} periods/s"
        if key in cpu:
            text += f" (per CPU second: {cpu[key]:,.0f})"
        return text

    extra.append("twin: " + rate(result["twin_periods_per_s"], "twin_periods"))
    extra.append("twin + adaptive NN-MPC closed loop: "
                 + rate(result["closed_loop_periods_per_s"], "closed_loop_periods"))
    gd = result.get("closed_loop_gradient_descent_periods_per_s")
    if gd is not None:
        extra.append("twin + adaptive-gd closed loop: "
                     + rate(gd, "closed_loop_gradient_descent_periods"))
    cs = result.get("controller_step")
    if cs:
        extra.append(f"whole NNMPC.step while recording its problems (Python around the "
                     f"numba solver, plus the copies): median {cs['median_us']:.1f} µs")
    il = result.get("controller_in_loop_us")
    if il is not None:
        extra.append(f"the controller in the closed loop (closed-loop period less the twin's, "
                     f"per CPU second): {il:.1f} µs per period, "
                     f"{result['controller_in_loop_over_kernel']:.2f}x the kernel's median step")
    not_conv = [n for n, m in result["methods"].items() if m and not m.get("converged", True)]
    if not_conv:
        extra.append("not converged (mean cost excess above "
                     f"{result.get('converged_cost_excess', CONVERGED_COST_EXCESS):g}), left "
                     "out of every ratio: " + ", ".join(not_conv))
    return out + "\n\n" + "\n".join(extra)


def format_table6(result: dict[str, Any]) -> str:
    """The Table VI grid as text: median µs per (M, P), rows M, columns P."""
    cells = result["table6"]["cells"]
    ps = sorted({c["P"] for c in cells})
    ms = sorted({c["M"] for c in cells})
    val = {(c["M"], c["P"]): c["median_us"] for c in cells}
    head = "| M \\ P | " + " | ".join(str(p) for p in ps) + " |"
    lines = [head, "|---" * (len(ps) + 1) + "|"]
    for m in ms:
        row = [f"{val[(m, p)]:.0f}" if (m, p) in val else "" for p in ps]
        lines.append(f"| {m} | " + " | ".join(row) + " |")
    return "\n".join(lines)

