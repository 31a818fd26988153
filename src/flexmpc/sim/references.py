"""Reference force profiles (both ends), sampled at any times, with preview over a horizon."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from flexmpc.errors import InputError

__all__ = [
    "Reference",
    "ConstantReference",
    "StepReference",
    "RampReference",
    "SineReference",
    "ProfileReference",
    "make_reference",
    "BUILTIN_REFERENCES",
    "check_reference_forces",
    "MAX_FORCE_N",
    "MAX_PROFILE_TIME_S",
    "MAX_PROFILE_ROWS",
    "REFERENCE_NAMES",
    "REFERENCE_KINDS",
    "reference_from_spec",
]

#: Largest reference force any profile may ask for, N (the module's contact forces are tens of
#: newtons; a machine's own reach, see :func:`check_reference_forces`, is usually lower).
MAX_FORCE_N = 100.0
#: Latest time a reference profile may name, s (one day).
MAX_PROFILE_TIME_S = 86_400.0
#: Most rows a reference profile file may hold.
MAX_PROFILE_ROWS = 1_000_000


class Reference:
    """A force reference for the two ends.

    Subclasses implement :meth:`values_N`.

    Attributes
    ----------
    duration_s : float
        The profile's natural length, s.
    kind : str
        The built-in references' name (``"step"``, ...; :data:`REFERENCE_KINDS`); ``""`` for
        the others.
    """
    duration_s: float = 10.0
    kind: ClassVar[str] = ""

    def to_spec(self) -> dict[str, Any]:
        """The reference as plain data, ``{"kind": ..., its parameters}`` (JSON-ready; a
        task's argument), which :func:`reference_from_spec` turns back into it."""
        if not self.kind:
            raise InputError(f"{type(self).__name__} has no spec; only the built-in references "
                             f"({', '.join(REFERENCE_KINDS)}) do")
        out: dict[str, Any] = {"kind": self.kind}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            out[f.name] = ([list(x) if isinstance(x, tuple) else x for x in v]
                           if isinstance(v, tuple) else v)
        return out

    def values_N(self, t_s: np.ndarray) -> np.ndarray:
        """Reference at times ``t_s`` (shape (n,), s) as shape (n, 2), N."""
        raise NotImplementedError

    def preview(self, t_s: float, steps: int, period_s: float) -> np.ndarray:
        """The ``steps`` future samples ``r(t+T), ..., r(t+steps*T)``, shape (steps, 2), N."""
        return self.values_N(t_s + period_s * np.arange(1, steps + 1))

    def force_range_N(self) -> tuple[np.ndarray, np.ndarray]:
        """Smallest and largest force the reference asks for, per end, shapes (2,), N.

        The default samples the natural duration at 10,001 points; subclasses give it exactly.
        """
        v = self.values_N(np.linspace(0.0, float(self.duration_s), 10_001))
        return v.min(axis=0), v.max(axis=0)


def _pair(value, name: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (2,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0) or np.any(arr > 100.0):
        raise InputError(f"{name} must be a force in [0, 100] N per end, got {value!r}")
    return arr


@dataclass(frozen=True)
class ConstantReference(Reference):
    """Hold ``level_N`` (scalar or per end) for ``duration_s``.

    Parameters
    ----------
    level_N : float or (inner, outer)
        Force, N.
    duration_s : float
        Length, s.
    """
    kind: ClassVar[str] = "constant"
    level_N: float | tuple[float, float] = 12.0
    duration_s: float = 20.0

    def values_N(self, t_s):
        lv = _pair(self.level_N, "level_N")
        return np.tile(lv, (np.size(t_s), 1))

    def force_range_N(self):
        lv = _pair(self.level_N, "level_N")
        return lv.copy(), lv.copy()


@dataclass(frozen=True)
class StepReference(Reference):
    """Piecewise-constant levels, each held ``hold_s`` (the paper's step test, Fig. 9).

    Parameters
    ----------
    levels_N : sequence, shape (n,) or (n, 2)
        Forces, N: both ends alike, or (inner, outer) per level.
    hold_s : float
        Time each level is held, s.
    """
    kind: ClassVar[str] = "step"
    levels_N: tuple = (12.0, 14.0, 11.0, 13.0, 12.0)
    hold_s: float = 2.0

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        return self.hold_s * len(self.levels_N)

    def values_N(self, t_s):
        lv = np.asarray(self.levels_N, dtype=float)
        lv = np.column_stack([lv, lv]) if lv.ndim == 1 else lv
        idx = np.clip((np.asarray(t_s, dtype=float) // self.hold_s).astype(int), 0, len(lv) - 1)
        return lv[idx]

    def force_range_N(self):
        lv = np.asarray(self.levels_N, dtype=float)
        lv = np.column_stack([lv, lv]) if lv.ndim == 1 else lv
        return lv.min(axis=0), lv.max(axis=0)


@dataclass(frozen=True)
class RampReference(Reference):
    """Hold ``low_N``, ramp to ``high_N`` over ``ramp_s``, hold, ramp back (Fig. 10).

    Parameters
    ----------
    low_N, high_N : float
        Forces at both ends, N.
    hold_s : float
        Length of each of the three holds, s.
    ramp_s : float
        Length of each ramp, s.
    """
    kind: ClassVar[str] = "ramp"
    low_N: float = 11.0
    high_N: float = 14.0
    hold_s: float = 1.5
    ramp_s: float = 3.0

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        return 3 * self.hold_s + 2 * self.ramp_s

    def values_N(self, t_s):
        t = np.asarray(t_s, dtype=float)
        h, r = self.hold_s, self.ramp_s
        knots_t = [0.0, h, h + r, 2 * h + r, 2 * h + 2 * r, 3 * h + 2 * r]
        knots_v = [self.low_N, self.low_N, self.high_N, self.high_N, self.low_N, self.low_N]
        v = np.interp(t, knots_t, knots_v)
        return np.column_stack([v, v])

    def force_range_N(self):
        lo, hi = min(self.low_N, self.high_N), max(self.low_N, self.high_N)
        return np.full(2, float(lo)), np.full(2, float(hi))


@dataclass(frozen=True)
class SineReference(Reference):
    """``mean_N + amplitude_N sin(2 pi f t)`` at both ends (Fig. 11).

    Parameters
    ----------
    mean_N, amplitude_N : float
        Forces, N.
    frequency_Hz : float
    duration_s : float
        Length, s.
    """
    kind: ClassVar[str] = "sine"
    mean_N: float = 12.5
    amplitude_N: float = 1.5
    frequency_Hz: float = 0.2
    duration_s: float = 10.0

    def values_N(self, t_s):
        t = np.asarray(t_s, dtype=float)
        v = self.mean_N + self.amplitude_N * np.sin(2 * np.pi * self.frequency_Hz * t)
        return np.column_stack([v, v])

    def force_range_N(self):
        a = abs(float(self.amplitude_N))
        return np.full(2, self.mean_N - a), np.full(2, self.mean_N + a)


class ProfileReference(Reference):
    """A user's profile: rows of (time_s, ref_inner_N, ref_outer_N), each held to the next row.

    Parameters
    ----------
    time_s : ndarray, shape (n,)
        Strictly increasing, starting at 0 or later.
    values_N : ndarray, shape (n, 2)
    """
    def __init__(self, time_s: np.ndarray, values_N: np.ndarray) -> None:
        t = np.asarray(time_s, dtype=float)
        v = np.asarray(values_N, dtype=float)
        if t.ndim != 1 or v.shape != (t.size, 2) or t.size < 1:
            raise InputError("a reference profile needs rows of time_s, ref_inner_N, ref_outer_N")
        for name, arr in (("time_s", t), ("ref_inner_N", v[:, 0]), ("ref_outer_N", v[:, 1])):
            bad = np.where(~np.isfinite(arr))[0]
            if bad.size:
                raise InputError(f"reference profile: row {bad[0] + 1}, column {name!r} is not finite")
        dec = np.where(np.diff(t) <= 0)[0]
        if dec.size:
            raise InputError(
                f"reference profile: row {dec[0] + 2}, column 'time_s' ({t[dec[0] + 1]}) is not "
                "after the row before it"
            )
        if t[0] < 0 or t[-1] > MAX_PROFILE_TIME_S:
            row = 1 if t[0] < 0 else t.size
            raise InputError(
                f"reference profile: row {row}, column 'time_s' ({t[row - 1]} s) is outside "
                f"[0, {MAX_PROFILE_TIME_S:.0f}] s"
            )
        for k, col in enumerate(("ref_inner_N", "ref_outer_N")):
            bad = np.where((v[:, k] < 0.0) | (v[:, k] > MAX_FORCE_N))[0]
            if bad.size:
                raise InputError(
                    f"reference profile: row {bad[0] + 1}, column {col!r} ({v[bad[0], k]} N) is "
                    f"outside [0, {MAX_FORCE_N:.0f}] N"
                )
        self._t, self._v = t, v
        self.duration_s = float(t[-1] + (t[-1] - t[-2] if t.size > 1 else 1.0))

    def force_range_N(self):
        return self._v.min(axis=0), self._v.max(axis=0)

    @classmethod
    def from_csv(cls, path: str | Path) -> ProfileReference:
        """Read a CSV with columns ``time_s``, ``ref_inner_N``, ``ref_outer_N`` (a regular file
        of at most :data:`flexmpc._io.MAX_PROFILE_BYTES` and :data:`MAX_PROFILE_ROWS` rows)."""
        # lazy: pandas is slow to import; only tables and files need it
        import io

        import pandas as pd

        from flexmpc import _io

        raw = _io.read_bounded(path, max_bytes=_io.MAX_PROFILE_BYTES, what="reference file")
        path = Path(path)
        try:
            df = pd.read_csv(io.BytesIO(raw), nrows=MAX_PROFILE_ROWS + 1)
            if len(df) > MAX_PROFILE_ROWS:
                raise InputError(
                    f"reference file {str(path)!r} has more than {MAX_PROFILE_ROWS} rows"
                )
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - any parse failure is the user's file
            raise InputError(f"reference file {str(path)!r} is not a readable CSV: {exc}") from None
        for col in ("time_s", "ref_inner_N", "ref_outer_N"):
            if col not in df.columns:
                raise InputError(
                    f"reference file {str(path)!r} has no column {col!r} "
                    "(needs time_s, ref_inner_N, ref_outer_N)"
                )
        try:
            t = df["time_s"].to_numpy(dtype=float)
            v = df[["ref_inner_N", "ref_outer_N"]].to_numpy(dtype=float)
        except ValueError:
            raise InputError(f"reference file {str(path)!r} holds non-numeric values") from None
        return cls(t, v)

    def values_N(self, t_s):
        t = np.asarray(t_s, dtype=float)
        idx = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, self._t.size - 1)
        return self._v[idx]


#: The built-in references: their ``values_N`` are elementwise in time, so the previews of a block
#: of periods can be sampled at once (:func:`~flexmpc.sim.simulate_closed_loop`).
BUILTIN_REFERENCES: tuple[type[Reference], ...] = (
    ConstantReference, StepReference, RampReference, SineReference, ProfileReference
)


def check_reference_forces(ref: Reference, max_force_N, *, name: str = "reference",
                           param: str = "reference") -> None:
    """Refuse a reference that asks for a negative force or more than the machine can reach.

    Parameters
    ----------
    ref : Reference
    max_force_N : float or array_like, shape (2,)
        Largest force the machine reaches at each end, N (e.g. the twin's force at its largest
        command).
    name : str
        How to call the reference in the message.
    """
    lo, hi = ref.force_range_N()
    top = np.broadcast_to(np.asarray(max_force_N, dtype=float), (2,))
    for k, end in enumerate(("inner", "outer")):
        if not (np.isfinite(lo[k]) and np.isfinite(hi[k])) or lo[k] < 0.0:
            raise InputError(
                f"{name} asks for {lo[k]:.6g} N at the {end} end; forces must be in "
                f"[0, {top[k]:.4g}] N", param=param
            )
        if hi[k] > top[k]:
            raise InputError(
                f"{name} asks for {hi[k]:.6g} N at the {end} end; the machine reaches at most "
                f"{top[k]:.4g} N there (at its largest command)", param=param
            )


def make_reference(name: str, *, level_N: float = 12.0, max_force_N=MAX_FORCE_N) -> Reference:
    """The named reference (``step``, ``ramp``, ``sine``, ``constant``) or a CSV profile path.

    Parameters
    ----------
    name : str
    level_N : float
        Level of ``constant``, N.
    max_force_N : float or array_like, shape (2,)
        Largest force the machine reaches per end, N; a reference asking for more (or for a
        negative force) is refused (:func:`check_reference_forces`).

    Returns
    -------
    Reference
    """
    ref: Reference | None = None
    if name == "constant":
        lv = np.asarray(level_N, dtype=float)
        if not np.all(np.isfinite(lv)):
            raise InputError(f"level_N must be a finite force, N, got {level_N!r}", param="level_N")
        ref = ConstantReference(level_N=level_N)
    elif name in REFERENCE_KINDS:
        ref = REFERENCE_KINDS[name]()
    elif name.lower().endswith(".csv"):
        ref = ProfileReference.from_csv(name)
    if ref is not None:
        label = f"reference {name!r}" + (f" at level_N = {level_N}" if name == "constant" else "")
        check_reference_forces(ref, max_force_N, name=label,
                               param="level_N" if name == "constant" else "reference")
        return ref
    raise InputError(
        f"reference {name!r} is not one of {', '.join(REFERENCE_NAMES)} or a .csv profile",
        param="reference",
    )


#: The built-in references by their ``kind``.
REFERENCE_KINDS: dict[str, type[Reference]] = {
    cls.kind: cls for cls in (StepReference, RampReference, SineReference, ConstantReference)
}
#: Their names, the references a command line can name (besides a ``.csv`` profile).
REFERENCE_NAMES: tuple[str, ...] = tuple(REFERENCE_KINDS)


def reference_from_spec(spec: dict[str, Any]) -> Reference:
    """The built-in reference of a spec ``{"kind": ..., parameters}``
    (:meth:`Reference.to_spec`); lists stand for tuples."""
    kind = spec.get("kind") if isinstance(spec, dict) else None
    if kind not in REFERENCE_KINDS:
        raise InputError(f"reference kind must be one of {', '.join(REFERENCE_KINDS)}, "
                         f"got {kind!r}", param="reference")
    cls = REFERENCE_KINDS[kind]
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(spec) - names - {"kind"})
    if unknown:
        raise InputError(f"reference {kind!r} has no parameter {unknown[0]!r}; it takes "
                         f"{', '.join(sorted(names))}", param="reference")
    params = {k: (tuple(tuple(x) if isinstance(x, list) else x for x in v)
                  if isinstance(v, list) else v)
              for k, v in spec.items() if k != "kind"}
    return cls(**params)
