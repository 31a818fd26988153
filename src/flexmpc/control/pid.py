"""Per-end discrete PID with derivative filter, anti-windup, output limits and bumpless start;
with a static gain, two degrees of freedom: set-point weighting and a preview feedforward."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexmpc._limits import DEFAULT_INPUT_LIMITS_V
from flexmpc._validate import check_int, check_limit_pairs, check_number, replace_from_mapping
from flexmpc.control.protocol import ControllerInfo
from flexmpc.errors import InputError

__all__ = ["PIDConfig", "PIDController"]


def _pair(value: Any, name: str, *, low: float = 0.0, high: float = math.inf
          ) -> tuple[float, float]:
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (2,))
    except (TypeError, ValueError):
        arr = np.full(2, np.nan)
    if not np.all(np.isfinite(arr)) or np.any(arr < low) or np.any(arr > high):
        allowed = f">= {low}" if math.isinf(high) else f"in [{low}, {high}]"
        raise InputError(f"{name} must be two finite numbers {allowed} (inner, outer), "
                         f"got {value!r}", param=name)
    return (float(arr[0]), float(arr[1]))


@dataclass(frozen=True)
class PIDConfig:
    """Gains, limits and two-degree-of-freedom settings of :class:`PIDController` (per end:
    inner, outer).

    ``u(k) = P + I(k) + D (+ F)`` with ``P = kp (b r_fb - y(k))``, ``I(k) = I(k-1) + ki T e(k)``
    with ``e = r_fb - y(k)`` (the current error reaches ``u`` in the same period;
    back-calculation anti-windup with time constant ``tracking_time_s``, and ``I`` clamped to the
    output limits), ``D`` the filtered derivative of ``-y`` (no kick on set-point steps) with
    filter time ``derivative_filter_s``, ``b`` the set-point weight (``setpoint_weight``).

    Preview convention (``docs/control.md``): the controller is given ``r(k+1..k+K)``, ``K =
    preview_steps``. Without feedforward (``pid``) the feedback reference is ``r_fb = r(k+1)``
    (the sample ``u(k)`` acts on). With ``static_gain_N_per_V`` set (``pid-ff``, ``pid-2dof``)
    the feedback reference is ``r_fb = r(k)`` (the previous period's ``r(k+1)``: what the
    reading should show now) and the feedforward ``F = G^-1 x(k)`` carries the reference that
    the loop's delay and dominant lag make act now, ``x(k) = r(k + L)`` with the lead ``L =
    loop_delay_periods + dominant_lag_s / T`` periods (linear between preview samples),
    through the inverse of the static gain ``G``; with ``chain_filter_s`` ``tau > 0`` also
    through the inverse of a first-order sensor filter of that time constant, ``x(k) = (r(k+L)
    - a r(k+L-1)) / (1 - a)``, ``a = exp(-T / tau)``. ``pid-ff`` is the case ``K = L = 1``,
    ``b = 1``, no filter inverse.

    Attributes
    ----------
    kp_V_per_N, ki_V_per_N_s, kd_V_s_per_N : (float, float)
        Proportional (V/N), integral (V/(N s)) and derivative (V s/N) gains.
    derivative_filter_s : float
        First-order filter time of the derivative, s.
    tracking_time_s : float
        Anti-windup back-calculation time, s.
    control_period_s : float
        ``T``, s.
    input_limits_V : ((low, high), (low, high))
    static_gain_N_per_V : ((g11, g12), (g21, g22)) or None
        Static gain matrix of the plant at the operating point (force ``i`` per command ``j``,
        N/V; :func:`flexmpc.plant.small_signal_gain_N_per_V`) whose inverse is the reference
        feedforward; ``None`` (the default): no feedforward.
    setpoint_weight : (float, float)
        ``b`` in [0, 1]: the share of the reference in the proportional term (1: the error).
    preview_steps : int
        ``K``, the reference samples ``step`` takes, 1..100 (at least ``ceil(L)`` with a
        feedforward).
    loop_delay_periods : int
        Periods from a command to the first reading it moves, 1..10 (the twin's
        ``loop_delay_periods``: 1 on ``fast``, 2 on ``calibrated``).
    dominant_lag_s : float
        The loop's dominant first-order lag the feedforward leads by, s, in [0, 1].
    chain_filter_s : float
        Time constant of a first-order sensor filter the feedforward inverts, s, in [0, 1]
        (0: none); a stated property of the chain (the conditioner's setting), never fitted.
    """

    kp_V_per_N: tuple = (0.02, 0.02)
    ki_V_per_N_s: tuple = (10.0, 10.0)
    kd_V_s_per_N: tuple = (0.0, 0.0)
    derivative_filter_s: float = 0.02
    tracking_time_s: float = 0.05
    control_period_s: float = 0.01
    input_limits_V: tuple = field(default=DEFAULT_INPUT_LIMITS_V)
    static_gain_N_per_V: tuple | None = None
    setpoint_weight: tuple = (1.0, 1.0)
    preview_steps: int = 1
    loop_delay_periods: int = 1
    dominant_lag_s: float = 0.0
    chain_filter_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp_V_per_N", "ki_V_per_N_s", "kd_V_s_per_N"):
            object.__setattr__(self, name, _pair(getattr(self, name), name))
        object.__setattr__(self, "setpoint_weight",
                           _pair(self.setpoint_weight, "setpoint_weight", high=1.0))
        for name in ("derivative_filter_s", "tracking_time_s", "control_period_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < 1e3):
                raise InputError(f"{name} must be a positive time in s, got {v!r}", param=name)
        for name in ("dominant_lag_s", "chain_filter_s"):
            object.__setattr__(self, name, check_number(name, getattr(self, name), 0.0, 1.0,
                                                        label=f"{name} (s)"))
        object.__setattr__(self, "preview_steps",
                           check_int("preview_steps", self.preview_steps, 1, 100))
        object.__setattr__(self, "loop_delay_periods",
                           check_int("loop_delay_periods", self.loop_delay_periods, 1, 10))
        object.__setattr__(self, "input_limits_V",
                           check_limit_pairs("input_limits_V", self.input_limits_V))
        if self.static_gain_N_per_V is not None:
            try:
                g = np.asarray(self.static_gain_N_per_V, dtype=float)
            except (TypeError, ValueError):
                g = np.full(1, np.nan)
            bad = g.shape != (2, 2) or not np.all(np.isfinite(g))
            if bad or abs(np.linalg.det(g)) < 1e-9 * max(1.0, float(np.max(np.abs(g)))) ** 2:
                raise InputError(
                    "static_gain_N_per_V must be an invertible 2x2 matrix of finite gains "
                    f"(N/V), got {self.static_gain_N_per_V!r}", param="static_gain_N_per_V"
                )
            object.__setattr__(self, "static_gain_N_per_V", tuple(map(tuple, g.tolist())))
            if self.preview_steps < self.lead_rows:
                raise InputError(
                    f"preview_steps must be at least {self.lead_rows}, the rows the feedforward "
                    f"reads (loop_delay_periods {self.loop_delay_periods} + dominant_lag_s "
                    f"{self.dominant_lag_s:g} s / control_period_s {self.control_period_s:g} s"
                    f" = {self.lead_periods:g} periods), got {self.preview_steps}",
                    param="preview_steps")

    @property
    def lead_periods(self) -> float:
        """``L``: how far ahead of ``r(k)`` the feedforward reads the reference, periods."""
        return self.loop_delay_periods + self.dominant_lag_s / self.control_period_s

    @property
    def lead_rows(self) -> int:
        """The preview rows the feedforward reads: ``ceil(L)`` (to 1e-9 periods)."""
        return int(math.ceil(self.lead_periods - 1e-9))

    @classmethod
    def from_mapping(cls, values: dict[str, Any], base: PIDConfig | None = None) -> PIDConfig:
        """Config from a mapping (a TOML ``[controller]`` table); unknown keys are refused."""
        vals = {k: (tuple(tuple(x) if isinstance(x, list) else x for x in v)
                    if isinstance(v, list) else v) for k, v in values.items()}
        return replace_from_mapping(cls, vals, base, what="PID")


class PIDController:
    """Two PID loops, inner command from inner force, outer from outer; with a static gain,
    coupled through the feedforward ``G^-1 x(k)`` (:class:`PIDConfig`).

    Parameters
    ----------
    config : PIDConfig, optional
    name : str
    """

    def __init__(self, config: PIDConfig | None = None, *, name: str = "pid") -> None:
        self.config = config or PIDConfig()
        self.name = name
        c = self.config
        self.preview_steps = c.preview_steps
        self._kp = np.array(c.kp_V_per_N)
        self._ki = np.array(c.ki_V_per_N_s)
        self._kd = np.array(c.kd_V_s_per_N)
        self._b = np.array(c.setpoint_weight)
        lim = np.asarray(c.input_limits_V)
        self._lo, self._hi = lim[:, 0], lim[:, 1]
        self._ff = (None if c.static_gain_N_per_V is None
                    else np.linalg.inv(np.asarray(c.static_gain_N_per_V)))
        self._rows = 1 if self._ff is None else c.lead_rows
        self._filter_pole = (math.exp(-c.control_period_s / c.chain_filter_s)
                             if c.chain_filter_s > 0.0 else 0.0)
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

    def feedforward_reference_N(self, reference_now_N: np.ndarray,
                                reference_future_N: np.ndarray) -> np.ndarray:
        """``x(k)``, the reference the feedforward carries (before ``G^-1``), N, shape (2,).

        Parameters
        ----------
        reference_now_N : ndarray, shape (2,)
            ``r(k)``, N.
        reference_future_N : ndarray, shape (>= ceil(L), 2)
            ``r(k+1..)``, N.

        Raises
        ------
        InputError
            For other shapes.
        """
        c = self.config
        now, future = np.asarray(reference_now_N, float), np.asarray(reference_future_N, float)
        if now.shape != (2,) or future.ndim != 2 or future.shape[1] != 2 \
                or future.shape[0] < self._rows:
            raise InputError(f"reference_now_N must be (2,) and reference_future_N at least "
                             f"({self._rows}, 2), got {now.shape} and {future.shape}",
                             param="reference_future_N")
        rows = np.vstack([now, future[: self._rows]])

        def at(lead: float) -> np.ndarray:  # r(k + lead), linear between the samples
            i = min(int(math.floor(lead + 1e-9)), rows.shape[0] - 1)
            frac = min(max(lead - i, 0.0), 1.0)
            if frac <= 1e-9 or i + 1 >= rows.shape[0]:  # on a sample (to rounding), or the last
                return rows[i]
            return (1.0 - frac) * rows[i] + frac * rows[i + 1]

        x = at(c.lead_periods)
        if self._filter_pole > 0.0:
            a = self._filter_pole
            x = (x - a * at(c.lead_periods - 1.0)) / (1.0 - a)
        return x

    def step(self, y_measured: np.ndarray, reference_future: np.ndarray) -> np.ndarray:
        """One period: ``y(k)`` (2,) N and the reference ``r(k+1..)`` (rows, 2) N to ``u`` V;
        the rows read: 1 without feedforward, ``ceil(L)`` with it (:class:`PIDConfig`)."""
        t0 = time.perf_counter()
        y = np.asarray(y_measured, dtype=float)
        if y.shape != (2,) or not np.all(np.isfinite(y)):
            raise InputError(
                f"y_measured must be two finite forces (inner, outer) in N, got {y_measured!r}"
            )
        r = np.asarray(reference_future, dtype=float)
        if r.ndim != 2 or r.shape[1] != 2 or r.shape[0] < self._rows \
                or not np.all(np.isfinite(r[: self._rows])):
            raise InputError(f"reference_future must be at least {self._rows} row(s) of finite "
                             f"(inner, outer) N, got shape {r.shape}", param="reference_future")
        c = self.config
        dt = c.control_period_s
        r_next = r[0].copy()
        if self._ff is None:
            r_fb = r_next
            ff = 0.0
        else:
            r_fb = r_next if self._r_prev is None else self._r_prev
            ff = self._ff @ self.feedforward_reference_N(r_fb, r)
        e = r_fb - y
        prop = self._kp * (self._b * r_fb - y)
        self._r_prev = r_next
        a = c.derivative_filter_s / (c.derivative_filter_s + dt)
        self._deriv = a * self._deriv - self._kd / (c.derivative_filter_s + dt) * (y - self._y_prev)
        integ = self._integ + self._ki * dt * e
        if self._first:
            # bumpless: absorb every other part into the integrator, so u equals the last command
            integ = self._integ - prop - self._deriv - ff
            self._first = False
        v = prop + integ + self._deriv + ff
        u = np.clip(v, self._lo, self._hi)
        self._integ = integ + dt / c.tracking_time_s * (u - v)
        # the integrator (with the feedforward) held within the output limits
        np.clip(self._integ + ff, self._lo, self._hi, out=self._integ)
        self._integ -= ff
        self._y_prev = y
        status = "ok" if np.array_equal(u, v) else "saturated"
        self.last_info = ControllerInfo(solve_time_s=time.perf_counter() - t0, status=status)
        return u
