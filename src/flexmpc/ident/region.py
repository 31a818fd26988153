"""The working space of an identification: the command region that holds a force range.

A printer runs at many forces and often with the two ends set apart, so the model must be
identified where the controller will use it, not only in the paper's box (inner 4-5.5 V, outer
0.5-1.5 V, about 9-17 N on the twin).  :func:`find_command_region` finds, from a short static
sweep of the plant (the twin, or a machine through the same ``Plant`` interface), the command
box whose static forces cover every pair ``(f_inner, f_outer)`` with both forces in
``[low, high]`` and ``|f_inner - f_outer| <= max_split``; the pulse train then excites that box,
keeping only pulses whose predicted static forces lie in the working space
(:meth:`CommandRegion.accepts`), so the plant is never driven above the stated force range.

The sweep moves between neighbouring grid points by short ramps (a serpentine order), holds
each point and averages the load cells over the end of the hold:
1. a 3 x 3 grid over a start box (default the paper's) gives an affine static map;
2. the affine map's inverse at the vertices of the working space gives a first box, swept on a
   5 x 5 grid (points whose affine prediction is far outside the force range are skipped);
3. a quadratic fit of every point swept so far is inverted along the boundary of the working
   space; the bounding box of those commands, widened by ``margin`` of its width per side and
   clipped to the amplifier's range, is the region.  Boundary points whose command lies beyond
   the amplifier's range shrunk by ``actuator_margin`` are reported as unreachable.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexmpc._limits import DEFAULT_FORCE_RANGE_N, DEFAULT_MAX_SPLIT_N
from flexmpc.errors import InputError

__all__ = [
    "DEFAULT_FORCE_RANGE_N",
    "DEFAULT_MAX_SPLIT_N",
    "StaticMap",
    "CommandRegion",
    "sweep_static_map",
    "find_command_region",
    "working_space_vertices_N",
    "region_from_scaling",
    "model_region",
]

#: Share of the amplifier's range kept in reserve when a working-space point counts as reachable.
ACTUATOR_MARGIN = 0.10


def _quad_features(u_V: np.ndarray) -> np.ndarray:
    u = np.atleast_2d(np.asarray(u_V, dtype=float))
    a, b = u[:, 0], u[:, 1]
    return np.column_stack([np.ones_like(a), a, b, a * a, a * b, b * b])


def _affine_features(u_V: np.ndarray) -> np.ndarray:
    return _quad_features(u_V)[:, :3]


@dataclass(frozen=True)
class StaticMap:
    """Measured static forces of a plant and a least-squares fit of them.

    Attributes
    ----------
    u_V : ndarray, shape (n, 2)
        Held commands, V.
    y_N : ndarray, shape (n, 2)
        Mean load-cell forces at the end of each hold, N.
    coef : ndarray, shape (k, 2)
        Fit ``y = phi(u) @ coef`` with ``phi`` affine (k = 3) or quadratic (k = 6) in ``u``.
    """
    u_V: np.ndarray
    y_N: np.ndarray
    coef: np.ndarray

    @classmethod
    def fit(cls, u_V: np.ndarray, y_N: np.ndarray) -> StaticMap:
        """Fit the quadratic map when there are enough points (>= 9), else the affine one."""
        u = np.asarray(u_V, dtype=float)
        y = np.asarray(y_N, dtype=float)
        phi = _quad_features(u) if u.shape[0] >= 9 else _affine_features(u)
        coef, *_ = np.linalg.lstsq(phi, y, rcond=None)
        return cls(u.copy(), y.copy(), coef)

    @property
    def quadratic(self) -> bool:
        """Whether the fit is quadratic."""
        return self.coef.shape[0] == 6

    def predict_N(self, u_V: np.ndarray) -> np.ndarray:
        """Static forces at commands ``u_V`` (..., 2), N."""
        u = np.asarray(u_V, dtype=float)
        phi = _quad_features(u.reshape(-1, 2))[:, : self.coef.shape[0]]
        return (phi @ self.coef).reshape(u.shape)

    def gain_N_per_V(self, u_V: np.ndarray) -> np.ndarray:
        """Jacobian ``d y / d u`` (2, 2) of the fit at ``u_V``, N/V."""
        a, b = np.asarray(u_V, dtype=float)
        c = self.coef
        g = np.array([[c[1, 0], c[2, 0]], [c[1, 1], c[2, 1]]])
        if self.quadratic:
            for i in range(2):
                g[i, 0] += 2 * c[3, i] * a + c[4, i] * b
                g[i, 1] += c[4, i] * a + 2 * c[5, i] * b
        return g

    def inverse_V(self, y_N: np.ndarray, u0_V: np.ndarray) -> np.ndarray:
        """The command whose fitted static forces are ``y_N`` (2,), by Newton's method from
        ``u0_V``; NaN where it does not converge."""
        u = np.array(u0_V, dtype=float)
        target = np.asarray(y_N, dtype=float)
        for _ in range(50):
            r = self.predict_N(u) - target
            if np.max(np.abs(r)) < 1e-9:
                return u
            g = self.gain_N_per_V(u)
            if not np.all(np.isfinite(g)) or abs(np.linalg.det(g)) < 1e-9:
                break
            u = u - np.clip(np.linalg.solve(g, r), -1.0, 1.0)
        return u if np.max(np.abs(self.predict_N(u) - target)) < 1e-6 else np.full(2, np.nan)

    def max_fit_error_N(self) -> float:
        """Largest absolute residual of the fit over the swept points, N."""
        return float(np.max(np.abs(self.predict_N(self.u_V) - self.y_N)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"u_V": self.u_V.tolist(), "y_N": self.y_N.tolist(), "coef": self.coef.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StaticMap:
        """Inverse of :meth:`to_dict` (validated)."""
        try:
            u = np.asarray(d["u_V"], dtype=float)
            y = np.asarray(d["y_N"], dtype=float)
            coef = np.asarray(d["coef"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"static map must have u_V, y_N and coef arrays ({exc})") from None
        if (u.ndim != 2 or u.shape[1] != 2 or y.shape != u.shape or coef.shape not in ((3, 2), (6, 2))
                or not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))
                        and np.all(np.isfinite(coef)))):
            raise InputError("static map arrays have wrong shapes or non-finite values")
        return cls(u, y, coef)


def working_space_vertices_N(force_range_N: tuple[float, float], max_split_N: float
                             ) -> np.ndarray:
    """Vertices (k, 2) of the working space ``{low <= f_i <= high, |f_1 - f_2| <= split}``,
    counter-clockwise, N: a hexagon (a square when the split does not bind)."""
    lo, hi = force_range_N
    s = min(max_split_N, hi - lo)
    if s >= hi - lo:
        return np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]], dtype=float)
    return np.array([[lo, lo], [lo + s, lo], [hi, hi - s], [hi, hi], [hi - s, hi], [lo, lo + s]],
                    dtype=float)


def _boundary_N(force_range_N, max_split_N, per_edge: int = 12) -> np.ndarray:
    v = working_space_vertices_N(force_range_N, max_split_N)
    t = np.linspace(0.0, 1.0, per_edge, endpoint=False)[:, None]
    return np.vstack([v[i] + t * (v[(i + 1) % len(v)] - v[i]) for i in range(len(v))])


@dataclass(frozen=True)
class CommandRegion:
    """The command box that covers a working space, and the static map it was found from.

    Attributes
    ----------
    box_V : ndarray, shape (2, 2)
        Per channel ``[low, high]`` command, V: the pulse train's amplitude range.
    force_range_N : (float, float)
        Forces to hold at each end, N.
    max_split_N : float
        Largest difference between the two ends' forces, N.
    static_map : StaticMap or None
        The sweep behind the region (``None`` for an explicit box).
    unreachable_N : ndarray, shape (k, 2)
        Points of the working space's boundary whose static command lies beyond the amplifier's
        range shrunk by the actuator margin, N.
    source : str
        ``"static_sweep"``, ``"explicit_box"`` or ``"data"``.
    """
    box_V: np.ndarray
    force_range_N: tuple[float, float]
    max_split_N: float
    static_map: StaticMap | None = None
    unreachable_N: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    source: str = "static_sweep"

    def accepts(self, u_V: np.ndarray) -> np.ndarray:
        """Whether the predicted static forces of commands ``u_V`` (n, 2) lie in the working
        space (all ``True`` without a static map), shape (n,)."""
        u = np.atleast_2d(np.asarray(u_V, dtype=float))
        if self.static_map is None:
            return np.ones(u.shape[0], dtype=bool)
        f = self.static_map.predict_N(u)
        lo, hi = self.force_range_N
        return (np.all((f >= lo) & (f <= hi), axis=1)
                & (np.abs(f[:, 0] - f[:, 1]) <= self.max_split_N))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (stored in the model file's metadata as ``region``)."""
        return {
            "box_V": np.asarray(self.box_V).tolist(),
            "force_range_N": [float(v) for v in self.force_range_N],
            "max_split_N": float(self.max_split_N),
            "static_map": None if self.static_map is None else self.static_map.to_dict(),
            "unreachable_N": np.asarray(self.unreachable_N).reshape(-1, 2).tolist(),
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, d: Any) -> CommandRegion:
        """Inverse of :meth:`to_dict`; :class:`InputError` on a malformed entry."""
        if not isinstance(d, dict):
            raise InputError("region must be a JSON object")
        try:
            box = np.asarray(d["box_V"], dtype=float)
            fr = tuple(float(v) for v in d["force_range_N"])
            split = float(d["max_split_N"])
            unreachable = np.asarray(d.get("unreachable_N", []), dtype=float).reshape(-1, 2)
            source = str(d.get("source", "static_sweep"))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"region is malformed ({exc})") from None
        if (box.shape != (2, 2) or not np.all(np.isfinite(box)) or np.any(box[:, 0] >= box[:, 1])
                or len(fr) != 2 or not (0 <= fr[0] < fr[1]) or not split >= 0):
            raise InputError(f"region box_V {box.tolist()}, force_range_N {fr} or max_split_N "
                             f"{split} out of range")
        sm = d.get("static_map")
        return cls(box, fr, split, None if sm is None else StaticMap.from_dict(sm), unreachable,
                   source)


def _check_working_space(force_range_N, max_split_N) -> tuple[tuple[float, float], float]:
    try:
        lo, hi = (float(v) for v in force_range_N)
    except (TypeError, ValueError):
        raise InputError(f"force_range_N must be (low, high) in N, got {force_range_N!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.5 <= lo < hi <= 100.0):
        raise InputError(f"force_range_N must satisfy 0.5 <= low < high <= 100 N, got "
                         f"{list(force_range_N)}")
    split = float(max_split_N)
    if not (np.isfinite(split) and 0.0 <= split <= 50.0):
        raise InputError(f"max_split_N must be in [0, 50] N, got {max_split_N!r}")
    return (lo, hi), split


def _grid(box_V: np.ndarray, n: int) -> np.ndarray:
    """An n x n serpentine grid over ``box_V``: consecutive points are neighbours."""
    a = np.linspace(box_V[0, 0], box_V[0, 1], n)
    b = np.linspace(box_V[1, 0], box_V[1, 1], n)
    rows = [[(x, y) for y in (b if i % 2 == 0 else b[::-1])] for i, x in enumerate(a)]
    return np.array([p for r in rows for p in r], dtype=float)


def sweep_static_map(plant: Any, commands_V: np.ndarray, *, hold_s: float = 0.4,
                     average_s: float = 0.2, ramp_s: float = 0.1, seed: int | None = 0,
                     start: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Hold each command in turn and average the plant's readings over the end of each hold.

    Parameters
    ----------
    plant : Plant
        Reset at the first command (``reset(seed=..., u0_V=...)`` where it takes ``u0_V``).
    commands_V : ndarray, shape (n, 2)
        Commands in sweep order, V (within ``plant.input_limits_V``).
    hold_s, average_s, ramp_s : float
        Hold per point, the averaged end of it, and the linear ramp from the previous point, s.
    seed : int or None
        Passed to ``plant.reset``.
    start : bool
        Reset the plant first (``False``: continue from its present state and last command).

    Returns
    -------
    u_V, y_N : ndarray, shape (n, 2)
        The commands and their mean forces, N.
    """
    cmds = np.asarray(commands_V, dtype=float)
    if cmds.ndim != 2 or cmds.shape[1] != 2 or not np.all(np.isfinite(cmds)):
        raise InputError(f"commands_V must be finite (n, 2) volts, got shape {cmds.shape}")
    lim = np.asarray(plant.input_limits_V, dtype=float)
    if np.any(cmds < lim[:, 0]) or np.any(cmds > lim[:, 1]):
        raise InputError(f"sweep commands must lie within the plant's limits {lim.tolist()} V")
    dt = float(plant.control_period_s)
    n_hold = max(2, int(round(hold_s / dt)))
    n_avg = min(n_hold, max(1, int(round(average_s / dt))))
    n_ramp = max(0, int(round(ramp_s / dt)))
    if start:
        kwargs: dict[str, Any] = {"seed": seed}
        if "u0_V" in inspect.signature(plant.reset).parameters:
            kwargs["u0_V"] = cmds[0]
        plant.reset(**kwargs)
    prev = cmds[0]
    y_mean = np.empty_like(cmds)
    for i, u in enumerate(cmds):
        for k in range(1, n_ramp + 1):
            plant.step(prev + (u - prev) * k / (n_ramp + 1))
        acc = np.zeros(2)
        for k in range(n_hold):
            y = np.asarray(plant.step(u), dtype=float)
            if k >= n_hold - n_avg:
                acc += y
        y_mean[i] = acc / n_avg
        prev = u
    return cmds, y_mean


def find_command_region(
    plant: Any,
    force_range_N: tuple[float, float] = DEFAULT_FORCE_RANGE_N,
    max_split_N: float = DEFAULT_MAX_SPLIT_N,
    *,
    start_box_V: Any = ((4.0, 5.5), (0.5, 1.5)),
    margin: float = 0.05,
    actuator_margin: float = ACTUATOR_MARGIN,
    seed: int | None = 0,
    hold_s: float = 0.4,
) -> CommandRegion:
    """The command box that covers a working space, from a static sweep of ``plant``.

    Parameters
    ----------
    plant : Plant
        With ``input_limits_V`` and ``control_period_s``.
    force_range_N : (low, high)
        Forces to hold at each end, N (default 6-20).
    max_split_N : float
        Largest difference between the two ends, N (default 4).
    start_box_V : (2, 2)
        Box of the first 3 x 3 sweep, V (default the paper's).
    margin : float
        Widening of the final box per side, as a share of its width.
    actuator_margin : float
        Share of the amplifier's range kept in reserve for "reachable".
    seed : int or None
        Seed of the plant's reset.
    hold_s : float
        Hold per sweep point, s.

    Returns
    -------
    CommandRegion
    """
    (lo, hi), split = _check_working_space(force_range_N, max_split_N)
    lim = np.asarray(plant.input_limits_V, dtype=float)
    start = np.clip(np.asarray(start_box_V, dtype=float), lim[:, :1], lim[:, 1:])
    u1, y1 = sweep_static_map(plant, _grid(start, 3), seed=seed, hold_s=hold_s)
    affine = StaticMap(u1, y1, np.linalg.lstsq(_affine_features(u1), y1, rcond=None)[0])
    g = affine.gain_N_per_V(np.zeros(2))
    if not np.all(np.isfinite(g)) or abs(np.linalg.det(g)) < 1e-6:
        raise InputError("the static sweep found no usable gain from commands to forces "
                         "(is the roller in contact and are the load cells connected?)")
    centre = start.mean(axis=1)
    verts = working_space_vertices_N((lo, hi), split)
    first = np.array([affine.inverse_V(v, centre) for v in verts])
    box1 = np.column_stack([first.min(axis=0), first.max(axis=0)])
    width = box1[:, 1] - box1[:, 0]
    box1 = np.clip(box1 + np.outer(width * margin, [-1.0, 1.0]), lim[:, :1], lim[:, 1:])
    grid2 = _grid(box1, 5)
    f2 = affine.predict_N(grid2)
    guard_N = 0.25 * (hi - lo)
    safe = (np.all((f2 >= lo - guard_N) & (f2 <= hi + guard_N), axis=1)
            & (np.abs(f2[:, 0] - f2[:, 1]) <= split + guard_N))
    u2, y2 = sweep_static_map(plant, grid2[safe], start=False, hold_s=hold_s)
    smap = StaticMap.fit(np.vstack([u1, u2]), np.vstack([y1, y2]))
    pts = _boundary_N((lo, hi), split)
    cmds = np.array([smap.inverse_V(p, affine.inverse_V(p, centre)) for p in pts])
    span = lim[:, 1] - lim[:, 0]
    inner_lo = lim[:, 0] + actuator_margin * span
    inner_hi = lim[:, 1] - actuator_margin * span
    ok = np.all(np.isfinite(cmds), axis=1)
    reach = ok & np.all((cmds >= inner_lo) & (cmds <= inner_hi), axis=1)
    if not ok.any():
        raise InputError("the static map could not be inverted on the working space")
    box = np.column_stack([cmds[ok].min(axis=0), cmds[ok].max(axis=0)])
    width = box[:, 1] - box[:, 0]
    box = np.clip(box + np.outer(width * margin, [-1.0, 1.0]), lim[:, :1], lim[:, 1:])
    return CommandRegion(box, (lo, hi), split, smap, pts[~reach], "static_sweep")


def region_from_scaling(u_min_V, u_max_V, y_min_N, y_max_N) -> CommandRegion:
    """The region a model's scaling implies when none was recorded (format version 1, or a
    network fitted outside :func:`~flexmpc.ident.identify_on_data`): its command box and the
    force range common to both ends."""
    box = np.column_stack([np.asarray(u_min_V, float), np.asarray(u_max_V, float)])
    lo = float(np.max(y_min_N))
    hi = float(np.min(y_max_N))
    if not hi > lo:
        lo, hi = float(np.min(y_min_N)), float(np.max(y_max_N))
    return CommandRegion(box, (max(lo, 0.0), hi), hi - max(lo, 0.0), source="scaling")


def model_region(model: Any) -> CommandRegion:
    """The region of a fitted ``NarxNet``: the one recorded at identification, else the one its
    scaling implies."""
    meta = getattr(model, "metadata_", None) or {}
    if meta.get("region") is not None:
        return CommandRegion.from_dict(meta["region"])
    sc = model.scaler_
    return region_from_scaling(sc.u_min_, sc.u_max_, sc.y_min_, sc.y_max_)
