"""Compile an exported C step with the system C compiler and call it through ctypes.

For the tests and the benchmark: :class:`CompiledStep` runs the generated ``flexmpc_step`` in
this process, and :meth:`CompiledStep.replay` times a whole sequence of steps inside C (with
``clock_gettime``), so that no Python or ctypes overhead enters the figures.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from flexmpc._io import write_text
from flexmpc.codegen.c_step import CSource, generate_c
from flexmpc.control.nnmpc import NNMPC
from flexmpc.errors import InputError

__all__ = ["find_compiler", "compile_step", "CompiledStep", "CFLAGS"]

#: Flags of the build: ISO C99, optimised, multiply and add kept apart as in the Python step.
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared")

_REPLAY = r"""
/* flexmpc_replay.c: time a sequence of steps inside C (test and benchmark harness). */
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "flexmpc_step.h"

static long long now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long long)t.tv_sec * 1000000000LL + (long long)t.tv_nsec;
}

/* the last step's cost (4) and iterations */
double flexmpc_harness_cost(const flexmpc_state *s)
{
    return s->cost;
}

int flexmpc_harness_iterations(const flexmpc_state *s)
{
    return s->iterations;
}

/* n steps: y (n, 2), ref (n, PREVIEW, 2) in; u (n, 2), cost (n), t_ns (n) out */
int flexmpc_replay(flexmpc_state *s, int n, const double *y, const double *ref, double *u,
                   double *cost, long long *t_ns)
{
    int k, worst = 0;
    for (k = 0; k < n; ++k) {
        long long t0 = now_ns();
        int st = flexmpc_step(s, y + 2 * k, (const double (*)[2])(ref + 2 * FLEXMPC_PREVIEW * k),
                              u + 2 * k);
        t_ns[k] = now_ns() - t0;
        cost[k] = s->cost;
        if (st > worst) worst = st;
    }
    return worst;
}
"""


def find_compiler() -> str | None:
    """The system C compiler (``$CC``, else ``cc``, ``gcc`` or ``clang`` on the PATH), or None."""
    env = os.environ.get("CC")
    candidates = [env] if env else []
    candidates += ["cc", "gcc", "clang"]
    for name in candidates:
        path = shutil.which(name) if name else None
        if path:
            return path
    return None


def compile_step(source: CSource, build_dir: str | Path, *, compiler: str | None = None
                 ) -> Path:
    """Compile ``source`` (plus the replay harness) into a shared library in ``build_dir``.

    Parameters
    ----------
    source : CSource
    build_dir : str or Path
        Created if missing; receives the sources and ``libflexmpc_step.so``.
    compiler : str, optional
        Default: :func:`find_compiler`.

    Returns
    -------
    Path
        The shared library.

    Raises
    ------
    InputError
        When no C compiler is found.
    RuntimeError
        When compilation fails (with the compiler's message).
    """
    cc = compiler or find_compiler()
    if cc is None:
        raise InputError("no C compiler found: set CC or install cc, gcc or clang")
    d = Path(build_dir)
    write_text(d / CSource.HEADER_NAME, source.header)
    write_text(d / CSource.SOURCE_NAME, source.source)
    write_text(d / "flexmpc_replay.c", _REPLAY)
    lib = d / "libflexmpc_step.so"
    cmd = [cc, *CFLAGS, "-Wall", "-Wextra", "-pedantic", "-o", str(lib),
           str(d / CSource.SOURCE_NAME), str(d / "flexmpc_replay.c"), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return lib


_D2 = ctypes.POINTER(ctypes.c_double)


class CompiledStep:
    """The exported step of ``controller``, compiled and loaded; the ``Controller`` protocol.

    Parameters
    ----------
    controller : NNMPC
        Exported with :func:`flexmpc.codegen.generate_c`; only its settings are used.
    build_dir : str or Path, optional
        Where to compile and keep the library (default: a scratch directory, removed once the
        library is loaded).
    compiler : str, optional

    Attributes
    ----------
    preview_steps : int
        Reference rows :meth:`step` reads (P).
    library : Path
    """

    def __init__(self, controller: NNMPC, *, build_dir: str | Path | None = None,
                 compiler: str | None = None) -> None:
        source = generate_c(controller)
        if build_dir is None:
            # build in a scratch directory, load, remove: the loaded library stays mapped
            tmp = tempfile.mkdtemp(prefix="flexmpc_c_")
            try:
                self.library = compile_step(source, tmp, compiler=compiler)
                self._lib = ctypes.CDLL(str(self.library))
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
        else:
            self.library = compile_step(source, build_dir, compiler=compiler)
            self._lib = ctypes.CDLL(str(self.library))
        lib = self._lib
        lib.flexmpc_state_size.restype = ctypes.c_ulong
        lib.flexmpc_init.argtypes = [ctypes.c_void_p]
        lib.flexmpc_reset.argtypes = [ctypes.c_void_p, _D2, _D2]
        lib.flexmpc_step.argtypes = [ctypes.c_void_p, _D2, _D2, _D2]
        lib.flexmpc_step.restype = ctypes.c_int
        lib.flexmpc_bias.argtypes = [ctypes.c_void_p, _D2, _D2]
        lib.flexmpc_replay.argtypes = [ctypes.c_void_p, ctypes.c_int, _D2, _D2, _D2, _D2,
                                       ctypes.POINTER(ctypes.c_longlong)]
        lib.flexmpc_replay.restype = ctypes.c_int
        lib.flexmpc_harness_cost.argtypes = [ctypes.c_void_p]
        lib.flexmpc_harness_cost.restype = ctypes.c_double
        lib.flexmpc_harness_iterations.argtypes = [ctypes.c_void_p]
        lib.flexmpc_harness_iterations.restype = ctypes.c_int
        self._state = ctypes.create_string_buffer(int(lib.flexmpc_state_size()))
        self.preview_steps = controller.config.prediction_horizon_steps
        self._n_y, self._n_u = controller.weights.n_y, controller.weights.n_u
        self._u = np.zeros(2)
        self._y = np.zeros(2)
        self._r = np.zeros((self.preview_steps, 2))
        self.status = 0
        lib.flexmpc_init(self._state)

    @staticmethod
    def _ptr(a: np.ndarray):
        return a.ctypes.data_as(_D2)

    def reset(self, y_past: np.ndarray, u_past: np.ndarray) -> None:
        """``flexmpc_reset`` with the last ``n_y`` rows of ``y_past`` (N) and ``n_u`` of
        ``u_past`` (V), oldest first."""
        y = np.ascontiguousarray(np.asarray(y_past, dtype=float)[-self._n_y:])
        u = np.ascontiguousarray(np.asarray(u_past, dtype=float)[-self._n_u:])
        if y.shape != (self._n_y, 2) or u.shape != (self._n_u, 2):
            raise InputError(
                f"y_past and u_past must have at least {self._n_y} and {self._n_u} rows of "
                f"(inner, outer), got shapes {y.shape} and {u.shape}"
            )
        self._lib.flexmpc_reset(self._state, self._ptr(y), self._ptr(u))

    def step(self, y_measured: np.ndarray, reference_future: np.ndarray) -> np.ndarray:
        """``flexmpc_step``: measurement (2,) N and preview (>= P, 2) N to the command (2,) V."""
        self._y[:] = y_measured
        self._r[:] = np.asarray(reference_future, dtype=float)[: self.preview_steps]
        self.status = int(self._lib.flexmpc_step(self._state, self._ptr(self._y),
                                                 self._ptr(self._r), self._ptr(self._u)))
        return self._u.copy()

    def last_cost(self) -> float:
        """Cost (4) the last step reached (``flexmpc_state.cost``)."""
        return float(self._lib.flexmpc_harness_cost(self._state))

    def last_iterations(self) -> int:
        """Iterations of the last step (``flexmpc_state.iterations``)."""
        return int(self._lib.flexmpc_harness_iterations(self._state))

    def bias(self) -> tuple[np.ndarray, np.ndarray]:
        """``flexmpc_bias``: output-layer bias (scaled) and input-disturbance estimate (V)."""
        b2, d = np.zeros(2), np.zeros(2)
        self._lib.flexmpc_bias(self._state, self._ptr(b2), self._ptr(d))
        return b2, d

    def replay(self, y_N: np.ndarray, ref_N: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Run ``n`` steps inside C from the current state, timing each one.

        Parameters
        ----------
        y_N : ndarray, shape (n, 2)
            Measurements, N.
        ref_N : ndarray, shape (n, P, 2)
            Reference previews, N.

        Returns
        -------
        u_V : ndarray, shape (n, 2)
        cost : ndarray, shape (n,)
            Cost (4) each step reached.
        step_ns : ndarray of int64, shape (n,)
            Wall time of each ``flexmpc_step`` call, ns (``CLOCK_MONOTONIC``).
        """
        y = np.ascontiguousarray(y_N, dtype=float)
        r = np.ascontiguousarray(ref_N, dtype=float)
        n = y.shape[0]
        if y.shape != (n, 2) or r.shape != (n, self.preview_steps, 2):
            raise InputError(
                f"y_N must be (n, 2) and ref_N (n, {self.preview_steps}, 2), got {y.shape} "
                f"and {r.shape}"
            )
        u = np.zeros((n, 2))
        cost = np.zeros(n)
        t = np.zeros(n, dtype=np.int64)
        self._lib.flexmpc_replay(self._state, n, self._ptr(y), self._ptr(r), self._ptr(u),
                                 self._ptr(cost), t.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)))
        return u, cost, t
