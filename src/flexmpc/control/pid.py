"""Per-end discrete PID with derivative filter, anti-windup, output limits and bumpless start."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexmpc._limits import DEFAULT_INPUT_LIMITS_V
from flexmpc._validate import check_limit_pairs, replace_from_mapping
from flexmpc.control.protocol import ControllerInfo
from flexmpc.errors import InputError

__all__ = ["PIDConfig", "PIDController"]


def _pair(value: Any, name: str, *, low: float = 0.0) -> tuple[float, float]:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (2,))
    if not np.all(np.isfinite(arr)) or np.any(arr < low):
        raise InputError(f"{name} must be two finite numbers >= {low} (inner, outer), got {value!r}")
    return (float(arr[0]), float(arr[1]))


@dataclass(frozen=True)
class PIDConfig:
    """Gains and limits of :class:`PIDController` (per end: inner, outer).

    ``u(k) = P + I(k) + D (+ F)`` with ``P = kp e(k)``, ``I(k) = I(k-1) + ki T e(k)`` (the
    current error reaches ``u`` in the same period; back-calculation anti-windup with time
    constant ``tracking_time_s``, and ``I`` clamped to the output limits), ``D`` the filtered
    derivative of ``-y`` (no kick on set-point steps) with filter time ``derivative_filter_s``.

    Preview convention (``docs/control.md``): every controller gets ``r(k+1..k+H)``. Without
    feedforward the error is ``e(k) = r(k+1) - y(k)`` (the sample ``u(k)`` acts on). With
    ``static_gain_N_per_V`` set (``pid-ff``, two degrees of freedom) the feedback error is
    ``e(k) = r(k) - y(k)`` (``r(k)``: the previous period's ``r(k+1)``) and the feedforward
    ``F = G^-1 r(k+1)`` carries the next reference through the inverse of the static gain.

    Attributes
    ----------
    kp_V_per_N, ki_V_per_N_s, kd_V_s_per_N : (float, float)
        Proportional (V/N), integral (V/(N s)) and derivative (V s/N) gains.
    derivative_filter_s : float
        First-order filter time of the derivative, s.
    tracking_time_s : float
        Anti-windup back-calculation time, s.
    control_period_s : float
    input_limits_V : ((low, high), (low, high))
    static_gain_N_per_V : ((g11, g12), (g21, g22)) or None
        Static gain matrix of the plant (force ``i`` per command ``j``, N/V) whose inverse is
        the reference feedforward; ``None`` (the default): no feedforward.
    """

    kp_V_per_N: tuple = (0.02, 0.02)
    ki_V_per_N_s: tuple = (10.0, 10.0)
    kd_V_s_per_N: tuple = (0.0, 0.0)
    derivative_filter_s: float = 0.02
    tracking_time_s: float = 0.05
    control_period_s: float = 0.01
    input_limits_V: tuple = field(default=DEFAULT_INPUT_LIMITS_V)
    static_gain_N_per_V: tuple | None = None

    def __post_init__(self) -> None:
        for name in ("kp_V_per_N", "ki_V_per_N_s", "kd_V_s_per_N"):
            object.__setattr__(self, name, _pair(getattr(self, name), name))
        for name in ("derivative_filter_s", "tracking_time_s", "control_period_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < 1e3):
                raise InputError(f"{name} must be a positive time in s, got {v!r}")
        object.__setattr__(self, "input_limits_V",
                           check_limit_pairs("input_limits_V", self.input_limits_V))
        if self.static_gain_N_per_V is not None:
            g = np.asarray(self.static_gain_N_per_V, dtype=float)
            bad = g.shape != (2, 2) or not np.all(np.isfinite(g))
            if bad or abs(np.linalg.det(g)) < 1e-9 * max(1.0, float(np.max(np.abs(g)))) ** 2:
                raise InputError(
                    "static_gain_N_per_V must be an invertible 2x2 matrix of finite gains "
                    f"(N/V), got {self.static_gain_N_per_V!r}"
                )
            object.__setattr__(self, "static_gain_N_per_V", tuple(map(tuple, g.tolist())))

    @classmethod
    def from_mapping(cls, values: dict[str, Any], base: PIDConfig | None = None) -> PIDConfig:
        """Config from a mapping (a TOML ``[controller]`` table); unknown keys are refused."""
        vals = {k: (tuple(tuple(x) if isinstance(x, list) else x for x in v)
                    if isinstance(v, list) else v) for k, v in values.items()}
        return replace_from_mapping(cls, vals, base, what="PID")


class PIDController:
    """Two independent PID loops, inner command from inner force, outer from outer.

    Parameters
    ----------
    config : PIDConfig, optional
    name : str
    """

    preview_steps = 1

    def __init__(self, config: PIDConfig | None = None, *, name: str = "pid") -> None:
        self.config = config or PIDConfig()
        self.name = name
        c = self.config
        self._kp = np.array(c.kp_V_per_N)
        self._ki = np.array(c.ki_V_per_N_s)
        self._kd = np.array(c.kd_V_s_per_N)
        lim = np.asarray(c.input_limits_V)
        self._lo, self._hi = lim[:, 0], lim[:, 1]
        self._ff = (None if c.static_gain_N_per_V is None
                    else np.linalg.inv(np.asarray(c.static_gain_N_per_V)))
        self._integ = np.zeros(2)
        self._deriv = np.zeros(2)
        self._y_prev = np.zeros(2)
        self._r_prev: np.ndarray | None = None
        self._first = True
        self.last_info = ControllerInfo()

    def reset(self, y_past: np.ndarray, u_past: np.ndarray) -> None:
        """Bumpless start: the first command equals the last of ``u_past`` (h, 2), V."""
        y = np.asarray(y_past, dtype=float)
        u = np.asarray(u_past, dtype=float)
        if y.ndim != 2 or y.shape[1] != 2 or y.shape[0] < 1 or not np.all(np.isfinite(y)):
            raise InputError(f"y_past must be rows of two finite forces, got shape {y.shape}")
        if u.ndim != 2 or u.shape[1] != 2 or u.shape[0] < 1 or not np.all(np.isfinite(u)):
            raise InputError(f"u_past must be rows of two finite voltages, got shape {u.shape}")
        self._integ = np.clip(u[-1], self._lo, self._hi).astype(float)
        self._deriv = np.zeros(2)
        self._y_prev = y[-1].copy()
        self._r_prev = None
        self._first = True
        self.last_info = ControllerInfo()

    def step(self, y_measured: np.ndarray, reference_future: np.ndarray) -> np.ndarray:
        """One period: ``y(k)`` (2,) N and the reference (>= 1, 2) N (row 0 used) to ``u`` V."""
        t0 = time.perf_counter()
        y = np.asarray(y_measured, dtype=float)
        if y.shape != (2,) or not np.all(np.isfinite(y)):
            raise InputError(
                f"y_measured must be two finite forces (inner, outer) in N, got {y_measured!r}"
            )
        r = np.asarray(reference_future, dtype=float)
        if r.ndim != 2 or r.shape[1] != 2 or r.shape[0] < 1 or not np.all(np.isfinite(r[0])):
            raise InputError(f"reference_future must be rows of (inner, outer) N, got {r.shape}")
        c = self.config
        dt = c.control_period_s
        r_next = r[0].copy()
        if self._ff is None:
            e = r_next - y
            ff = 0.0
        else:
            e = (r_next if self._r_prev is None else self._r_prev) - y
            ff = self._ff @ r_next
        self._r_prev = r_next
        a = c.derivative_filter_s / (c.derivative_filter_s + dt)
        self._deriv = a * self._deriv - self._kd / (c.derivative_filter_s + dt) * (y - self._y_prev)
        integ = self._integ + self._ki * dt * e
        if self._first:
            # bumpless: absorb every other part into the integrator, so u equals the last command
            integ = self._integ - self._kp * e - self._deriv - ff
            self._first = False
        v = self._kp * e + integ + self._deriv + ff
        u = np.clip(v, self._lo, self._hi)
        self._integ = integ + dt / c.tracking_time_s * (u - v)
        # the integrator (with the feedforward) held within the output limits
        np.clip(self._integ + ff, self._lo, self._hi, out=self._integ)
        self._integ -= ff
        self._y_prev = y
        status = "ok" if np.array_equal(u, v) else "saturated"
        self.last_info = ControllerInfo(solve_time_s=time.perf_counter() - t0, status=status)
        return u
