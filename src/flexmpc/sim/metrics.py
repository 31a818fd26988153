"""Metrics of a closed-loop run: the one place any tracking figure of flexmpc is computed.

Every figure is a pure function of plain arrays -- times ``t_s`` (n,), measured forces ``y_N``
(n, 2) and references ``r_N`` (n, 2) -- so that the simulation (:func:`summary` of a
:class:`~flexmpc.sim.SimResult`), the experiments, the report and the real-time runner
(:func:`tracking_metrics` on its own record) print the same numbers under the same names.

Definitions (the error is ``e = r - y``, per end; "after ``skip_s``" keeps the samples with
``t >= skip_s``):

- ``rmse_N``: ``sqrt(mean(e**2))`` per end after ``skip_s``.
- ``rmse_mean_N``: the mean of the two ends' ``rmse_N`` -- the "average RMSE" of the paper's
  Tables II and IV, which report one RMSE per end and average them (not the RMS over both ends
  pooled, which weighs the worse end more).
- ``rmse_true_force_N``: as ``rmse_N`` against the twin's true contact force.
- ``overshoot_true_force_pct`` (:func:`step_overshoot_pct`): per end, for each step of the
  reference (a jump of more than :data:`STEP_MIN_JUMP_N` between two samples, at sample ``k``,
  from ``r0`` to ``r1``), the peak of the twin's true contact force beyond the new set point in
  the step's direction, ``max(0, max(sign(r1 - r0) (f - r1)))``, over the samples from the
  step to :data:`OVERSHOOT_WINDOW_S` after it (or to the next step, if sooner), over the
  step's size ``|r1 - r0|``, in %: a down-step's undershoot counts as an up-step's overshoot;
  the mean over the steps (nan without a step, or where a step's window holds a non-finite
  force). It is what the print feels: behind a load-cell filter a controller can overdrive
  the stamp while the reading barely overshoots.
- ``line_width_deviation_um`` (:func:`line_width_deviation_um`): per end, after ``skip_s``,
  ``sqrt(mean((w(f) - w(r))**2))`` with ``w`` the width a contact force prints (the curve
  of Table V's fit the caller passes, ``docs/reproduce.md``), µm; reported, never judged.
- ``max_abs_error_N``: ``max(|e|)`` per end after ``skip_s``.
- ``steady_state_error_N``: ``mean(e)`` per end over the last :data:`STEADY_STATE_WINDOW_S`
  of the run (the samples with ``t > t_end - window_s``); ``late_rms_error_N`` is
  ``sqrt(mean(e**2))`` over the same window.  One second fits within the last level of every
  reference of the paper (the step's levels are held 1.5-2 s), so the window sees the settled
  loop rather than the last step's transient.
- ``mean_force_N``, ``peak_to_peak_force_N``: of ``y`` per end after ``skip_s``.
- ``overshoot_pct``, ``rise_time_ms``, ``time_to_90_ms``: for each step of the reference (a
  jump of more than :data:`STEP_MIN_JUMP_N` between two samples, from ``r0`` to ``r1``), over
  the samples from :data:`STEP_LEAD_S` before it (a previewing controller moves early; not
  before the previous step) to the next step, with ``f = (y - r0) / (r1 - r0)``: overshoot
  ``max(0, max(f) - 1)`` in % (the peak of ``overshoot_true_force_pct`` over this window, of
  the measured force: the paper's Table III figure); rise time from the first time ``f`` reaches 0.1 to the first it
  reaches 0.9, crossings interpolated linearly between samples; time to 90 % from the step to
  that crossing (negative if before it); each averaged over the steps.
- ``settling_time_s`` (:func:`step_settling`): for each step of the reference (as above, at
  sample ``k``, from ``r0`` to ``r1``) and each end, over the samples from the step to
  :data:`STEP_LEAD_S` before the next step (a previewing controller moves early for it) or to
  the record's end, the band is ``max(SETTLE_BAND_FRACTION |r1 - r0|,
  SETTLE_BAND_MIN_N)``; with ``e_f`` the trailing mean of ``e`` over :data:`SETTLE_FILTER_S`
  (the samples from the step on; a single noisy reading is no loop leaving its band: at 0.1 N
  the band is 7 standard deviations of the twin's load-cell noise, and a few hundred raw
  samples with runout and quantisation cross it by chance), the settling time is ``t[j] - t[k]``
  for the first sample ``j`` from which ``|e_f|`` stays within the band to the end of that
  segment (0 if it never leaves it), nan if the segment's last sample is outside it. ``settles_within_s`` (:func:`settles_within`):
  every step's settling time, both ends, at most the given time (true for a reference without
  a step).
- ``late_input_travel_V``: ``sum(|du|)`` per end over the last window;
  ``saturated_fraction``: the share of all samples with a command at an amplifier limit.
- ``solve_time_us``: median, 99th percentile and maximum of the controller's step time,
  leaving out the first :data:`SOLVE_TIME_WARMUP_STEPS` steps (first calls fill caches).
- ``rejected_samples`` (of a run on a machine): the readings the supervisor rejected (not
  finite, out of range, a spike, ...), which every figure of the run leaves out
  (:func:`counted_rows`); a reading of 1e308 would otherwise make every RMSE and mean infinite.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexmpc._json import jsonable
from flexmpc.errors import InputError
from flexmpc.sim.closed_loop import SimResult

__all__ = [
    "STEADY_STATE_WINDOW_S",
    "STEP_MIN_JUMP_N",
    "STEP_LEAD_S",
    "SOLVE_TIME_WARMUP_STEPS",
    "tracking_metrics",
    "counted_rows",
    "error_metrics",
    "input_metrics",
    "mean_force_N",
    "peak_to_peak_force_N",
    "rmse_N",
    "rmse_true_N",
    "steady_state_error_N",
    "max_abs_error_N",
    "step_response_metrics",
    "step_response",
    "OVERSHOOT_WINDOW_S",
    "step_overshoots",
    "step_overshoot_pct",
    "line_width_deviation_um",
    "SETTLE_BAND_FRACTION",
    "SETTLE_BAND_MIN_N",
    "SETTLE_FILTER_S",
    "step_settling",
    "settles_within",
    "solve_time_us",
    "status_counts",
    "summary",
]

#: Length of the final window of ``steady_state_error_N``, ``late_rms_error_N`` and
#: ``late_input_travel_V``, s.
STEADY_STATE_WINDOW_S = 1.0
#: First controller steps left out of ``solve_time_us``.
SOLVE_TIME_WARMUP_STEPS = 5
#: A jump of the reference between two samples larger than this is a step, N.
STEP_MIN_JUMP_N = 0.5
#: The search for a step's response starts this long before the step (a controller that
#: previews the reference moves early), s.
STEP_LEAD_S = 0.2
#: The true force's overshoot of a step is its peak within this long after the step, s.
OVERSHOOT_WINDOW_S = 1.0
#: Settling band of :func:`step_settling`: this share of the step's size, ...
SETTLE_BAND_FRACTION = 0.1
#: ... and at least this, N.
SETTLE_BAND_MIN_N = 0.1
#: The settling is judged on the error's trailing mean over this long, s (5 periods at 10 ms:
#: shorter than any oscillation the RMSE ratio would not show, longer than one noisy reading).
SETTLE_FILTER_S = 0.05
#: Tolerance of the window edges, s (sample times are multiples of the period in floats).
_EDGE_S = 1e-9


# ------------------------------------------------------------------------- on plain arrays

def _force_trajectories(t_s, f_N, r_N) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``t_s`` (n,), ``f_N`` and ``r_N`` (n, 2) as float arrays; InputError on other shapes."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    f = np.asarray(f_N, dtype=float)
    r = np.asarray(r_N, dtype=float)
    if f.shape != (t.size, 2) or r.shape != (t.size, 2):
        raise InputError(f"f_N and r_N must have shape ({t.size}, 2) as t_s has {t.size} "
                         f"samples, got {f.shape} and {r.shape}")
    return t, f, r

def _after(t_s: np.ndarray, skip_s: float) -> slice:
    """The samples with ``t >= skip_s``."""
    return slice(int(np.searchsorted(t_s, skip_s)), None)


def _last(t_s: np.ndarray, window_s: float) -> slice:
    """The samples of the last ``window_s`` of the run (``t > t_end - window_s``)."""
    return slice(int(np.searchsorted(t_s, t_s[-1] - window_s + _EDGE_S)), None)


def _rms(e: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(e * e, axis=0))


def _crossing_s(t: np.ndarray, frac: np.ndarray, level: float) -> float:
    """First time ``frac`` reaches ``level``, linearly interpolated between samples (nan if
    never)."""
    above = np.nonzero(frac >= level)[0]
    if above.size == 0:
        return np.nan
    i = int(above[0])
    if i == 0:
        return float(t[0])
    f0, f1 = frac[i - 1], frac[i]
    return float(t[i - 1] + (level - f0) / (f1 - f0) * (t[i] - t[i - 1]))


def _peak_beyond_pct(y: np.ndarray, r0: float, r1: float) -> float:
    """The one overshoot formula: the peak of ``y`` (shape (m,)) beyond the new set point
    ``r1`` in the step's direction, over the step's size ``|r1 - r0|``, in % (0 if it never
    passes ``r1``; nan if ``y`` is empty or holds a non-finite value)."""
    if y.size == 0 or not np.all(np.isfinite(y)):
        return float("nan")
    beyond = float(np.max(np.sign(r1 - r0) * (y - r1)))
    return max(0.0, beyond) / abs(r1 - r0) * 100.0


def _step_starts(r: np.ndarray, min_jump_N: float) -> np.ndarray:
    """The samples ``k`` at which the reference (shape (n,)) jumps by more than ``min_jump_N``
    from ``r[k - 1]``."""
    return np.nonzero(np.abs(np.diff(r)) > min_jump_N)[0] + 1


def _step_response(t_s: np.ndarray, y_N: np.ndarray, r_N: np.ndarray, *,
                   min_jump_N: float = STEP_MIN_JUMP_N, lead_s: float = STEP_LEAD_S
                   ) -> dict[str, np.ndarray]:
    out = {key: np.full(2, np.nan) for key in ("overshoot_pct", "rise_time_ms", "time_to_90_ms")}
    for c in range(2):
        r, y = r_N[:, c], y_N[:, c]
        ks = _step_starts(r, min_jump_N)
        per_step: list[tuple[float, float, float]] = []
        for i, k in enumerate(ks):
            start = max(int(np.searchsorted(t_s, t_s[k] - lead_s)), ks[i - 1] if i > 0 else 0)
            end = ks[i + 1] if i + 1 < ks.size else r.size
            r0, r1 = r[k - 1], r[k]
            frac = (y[start:end] - r0) / (r1 - r0)  # 0 at the old level, 1 at the new one
            a = _crossing_s(t_s[start:end], frac, 0.1)
            b = _crossing_s(t_s[start:end], frac, 0.9)
            per_step.append((_peak_beyond_pct(y[start:end], r0, r1), (b - a) * 1e3,
                             (b - t_s[k]) * 1e3))
        if per_step:
            vals = np.array(per_step)
            for j, key in enumerate(out):
                col = vals[:, j][np.isfinite(vals[:, j])]
                out[key][c] = float(np.mean(col)) if col.size else np.nan
    return out


def step_overshoots(t_s: np.ndarray, f_N: np.ndarray, r_N: np.ndarray, *,
                    within_s: float = OVERSHOOT_WINDOW_S,
                    min_jump_N: float = STEP_MIN_JUMP_N) -> list[dict[str, Any]]:
    """The overshoot of each step of the reference, per end (the definition of
    ``overshoot_true_force_pct`` in the module docstring).

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times, s, increasing.
    f_N : ndarray, shape (n, 2)
        The force judged (inner, outer), N: the twin's true contact force.
    r_N : ndarray, shape (n, 2)
        Reference (inner, outer), N.
    within_s : float
        The peak is sought over the samples with ``t_k <= t < t_k + within_s`` (and before the
        next step), s; positive.
    min_jump_N : float
        A jump of the reference between two samples larger than this is a step, N.

    Returns
    -------
    list of dict
        One per step and end, in time order: ``end`` (0 inner, 1 outer), ``time_s`` (of the
        step's first sample), ``jump_N`` (``r1 - r0``), ``overshoot_pct`` (nan where the window
        holds a non-finite force).

    Raises
    ------
    InputError
        On arrays of other shapes, or a ``within_s`` that is not a positive number.
    """
    t, f, r = _force_trajectories(t_s, f_N, r_N)
    if not (isinstance(within_s, (int, float)) and math.isfinite(within_s) and within_s > 0):
        raise InputError(f"within_s must be a positive number of seconds, got {within_s!r}")
    out: list[dict[str, Any]] = []
    for c in range(2):
        ks = _step_starts(r[:, c], min_jump_N)
        for i, k in enumerate(ks):
            end = int(np.searchsorted(t, t[k] + within_s - _EDGE_S))
            if i + 1 < ks.size:
                end = min(end, int(ks[i + 1]))
            r0, r1 = float(r[k - 1, c]), float(r[k, c])
            out.append({"end": c, "time_s": float(t[k]), "jump_N": r1 - r0,
                        "overshoot_pct": _peak_beyond_pct(f[k:end, c], r0, r1)})
    out.sort(key=lambda s: (s["time_s"], s["end"]))
    return out


def step_overshoot_pct(t_s: np.ndarray, f_N: np.ndarray, r_N: np.ndarray, *,
                       within_s: float = OVERSHOOT_WINDOW_S,
                       min_jump_N: float = STEP_MIN_JUMP_N) -> np.ndarray:
    """``overshoot_true_force_pct``: the mean over the reference's steps of each end's
    :func:`step_overshoots` (arguments as there).

    Returns
    -------
    ndarray, shape (2,)
        Mean overshoot per end, %; nan at an end without a step or with a step whose window
        holds a non-finite force.
    """
    steps = step_overshoots(t_s, f_N, r_N, within_s=within_s, min_jump_N=min_jump_N)
    out = np.full(2, np.nan)
    for c in range(2):
        vals = [s["overshoot_pct"] for s in steps if s["end"] == c]
        if vals:
            out[c] = float(np.mean(vals))
    return out


def line_width_deviation_um(t_s: np.ndarray, f_N: np.ndarray, r_N: np.ndarray,
                            width_curve: tuple[np.ndarray, np.ndarray], *,
                            skip_s: float = 0.0) -> np.ndarray:
    """RMS deviation of the line width a force prints from the width at the set point, per end.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times, s, increasing.
    f_N : ndarray, shape (n, 2)
        The force that prints (inner, outer), N: the twin's true contact force.
    r_N : ndarray, shape (n, 2)
        Reference (inner, outer), N.
    width_curve : (ndarray, ndarray), shapes (m,) and (m,)
        Contact forces, N, strictly increasing (m >= 2), and the line width each prints, µm
        (Table V's fit: :func:`flexmpc.experiments.line_width.line_width_curve`); between
        them linearly interpolated, beyond them held at the end values.
    skip_s : float
        Start-up left out (the samples with ``t >= skip_s`` count), s.

    Returns
    -------
    ndarray, shape (2,)
        ``sqrt(mean((w(f) - w(r))**2))`` per end, µm (nan without a counted sample).

    Raises
    ------
    InputError
        On arrays of other shapes, or a curve that is not finite and increasing in force.
    """
    t, f, r = _force_trajectories(t_s, f_N, r_N)
    force, width = (np.asarray(a, dtype=float).reshape(-1) for a in width_curve)
    if (force.size < 2 or force.shape != width.shape or not np.all(np.isfinite(force))
            or not np.all(np.isfinite(width)) or not np.all(np.diff(force) > 0)):
        raise InputError("width_curve must be two finite arrays of one length >= 2, forces "
                         f"strictly increasing, got forces {force.tolist()[:6]} and widths "
                         f"{width.tolist()[:6]}")
    after = _after(t, skip_s)
    if t[after].size == 0:
        return np.full(2, np.nan)
    dev = np.interp(f[after], force, width) - np.interp(r[after], force, width)
    return _rms(dev)


def counted_rows(y_N: np.ndarray, r_N: np.ndarray, rejected: Any = None) -> tuple[np.ndarray, int]:
    """The rows a figure counts, and how many were left out as rejected.

    Parameters
    ----------
    y_N, r_N : ndarray, shape (n, 2)
        Measured and reference forces, N.
    rejected : ndarray of bool, shape (n,), optional
        Rows whose reading was rejected (by the supervisor's measurement check); default: the
        rows with a non-finite reading.

    Returns
    -------
    rows : ndarray of bool, shape (n,)
        Finite reading and reference, not rejected.
    n_rejected : int
        Rows left out as rejected (``rejected``, or the non-finite readings by default).
    """
    y = np.asarray(y_N, dtype=float).reshape(-1, 2)
    r = np.asarray(r_N, dtype=float).reshape(-1, 2)
    finite_y = np.all(np.isfinite(y), axis=1)
    bad = ~finite_y if rejected is None else np.asarray(rejected, dtype=bool).reshape(-1)
    rows = finite_y & np.all(np.isfinite(r), axis=1) & ~bad
    return rows, int(np.count_nonzero(bad))


def error_metrics(y_N: np.ndarray, r_N: np.ndarray, rows: Any = None) -> dict[str, Any]:
    """``rmse_N``, ``max_abs_error_N``, ``mean_force_N`` and ``peak_to_peak_force_N`` per end over
    the chosen rows, and their count ``n_samples``; JSON-ready, ``None`` where no row is chosen.

    Parameters
    ----------
    y_N, r_N : ndarray, shape (n, 2)
        Measured and reference forces, N.
    rows : slice or ndarray of bool, shape (n,), optional
        The rows counted (default: all); the real-time runner leaves out the periods with a
        non-finite reading and counts only the engaged ones, say.
    """
    y = np.asarray(y_N, dtype=float).reshape(-1, 2)
    r = np.asarray(r_N, dtype=float).reshape(-1, 2)
    sel = slice(None) if rows is None else rows
    ys, e = y[sel], (r - y)[sel]
    if ys.shape[0] == 0:
        none = np.full(2, np.nan)
        out = dict.fromkeys(("rmse_N", "max_abs_error_N", "mean_force_N", "peak_to_peak_force_N"),
                            none)
    else:
        out = {"rmse_N": _rms(e), "max_abs_error_N": np.max(np.abs(e), axis=0),
               "mean_force_N": np.mean(ys, axis=0), "peak_to_peak_force_N": np.ptp(ys, axis=0)}
    return jsonable({"n_samples": int(ys.shape[0]), **out})


def tracking_metrics(
    t_s: np.ndarray,
    y_N: np.ndarray,
    r_N: np.ndarray,
    *,
    skip_s: float = 0.0,
    window_s: float = STEADY_STATE_WINDOW_S,
    true_force_N: np.ndarray | None = None,
    width_curve: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Every tracking figure of a record, JSON-ready (definitions in the module docstring).

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times, s, increasing, evenly spaced (n >= 1).
    y_N, r_N : ndarray, shape (n, 2)
        Measured and reference forces (inner, outer), N.
    skip_s : float
        Start-up left out of the RMSEs, maximum error, mean and peak-to-peak, s.
    window_s : float
        Length of the final window of the steady-state figures, s.
    true_force_N : ndarray, shape (n, 2), optional
        The twin's true contact force; adds ``rmse_true_force_N`` and
        ``overshoot_true_force_pct``.
    width_curve : (ndarray, ndarray), optional
        Forces (N) and the line widths they print (µm), as :func:`line_width_deviation_um`;
        with ``true_force_N``, adds ``line_width_deviation_um``.

    Returns
    -------
    dict
        ``n_samples``, ``finite`` (no non-finite reading), ``rmse_N``, ``rmse_mean_N``,
        ``max_abs_error_N``, ``steady_state_error_N``, ``late_rms_error_N``, ``mean_force_N``,
        ``peak_to_peak_force_N``, ``overshoot_pct``, ``rise_time_ms``, ``time_to_90_ms`` (pairs are [inner, outer];
        ``None`` where undefined, e.g. no step or a non-finite reading), and
        ``rmse_true_force_N`` and ``overshoot_true_force_pct`` where ``true_force_N`` is
        given, and ``line_width_deviation_um`` where ``width_curve`` is given too.
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y_N, dtype=float)
    r = np.asarray(r_N, dtype=float)
    after, last = _after(t, skip_s), _last(t, window_s)
    e = r - y
    window = error_metrics(y, r, after)
    rmse = _rms(e[after])
    out: dict[str, Any] = {
        "n_samples": int(t.size),
        "finite": bool(np.all(np.isfinite(y))),
        "rmse_N": rmse,
        "rmse_mean_N": float(np.mean(rmse)),
        "max_abs_error_N": window["max_abs_error_N"],
        "steady_state_error_N": np.mean(e[last], axis=0),
        "late_rms_error_N": _rms(e[last]),
        "mean_force_N": window["mean_force_N"],
        "peak_to_peak_force_N": window["peak_to_peak_force_N"],
        **_step_response(t, y, r),
    }
    if true_force_N is not None:
        true = np.asarray(true_force_N, dtype=float)
        out["rmse_true_force_N"] = _rms((r - true)[after])
        out["overshoot_true_force_pct"] = step_overshoot_pct(t, true, r)
        if width_curve is not None:
            out["line_width_deviation_um"] = line_width_deviation_um(t, true, r, width_curve,
                                                                     skip_s=skip_s)
    return jsonable(out)


def input_metrics(
    t_s: np.ndarray,
    u_V: np.ndarray,
    *,
    window_s: float = STEADY_STATE_WINDOW_S,
    limits_V: np.ndarray | None = None,
) -> dict[str, Any]:
    """How the command moved: ``late_input_travel_V`` (sum of |du| per end over the last
    ``window_s``) and, with the amplifier's ``limits_V`` (2, 2) [[lo, hi] per end],
    ``saturated_fraction`` (share of samples with a command within 1e-9 V of a limit)."""
    t = np.asarray(t_s, dtype=float)
    u = np.asarray(u_V, dtype=float)
    late = u[_last(t, window_s)]
    travel = np.abs(np.diff(late, axis=0)).sum(axis=0) if late.shape[0] > 1 else np.zeros(2)
    out: dict[str, Any] = {"late_input_travel_V": travel}
    if limits_V is not None:
        lim = np.asarray(limits_V, dtype=float)
        at = (u <= lim[:, 0] + 1e-9) | (u >= lim[:, 1] - 1e-9)
        out["saturated_fraction"] = float(np.mean(np.any(at, axis=1)))
    return jsonable(out)


def _solve_time_us(solve_time_s: np.ndarray) -> dict[str, float]:
    t = np.asarray(solve_time_s, dtype=float) * 1e6
    if t.size > SOLVE_TIME_WARMUP_STEPS:
        t = t[SOLVE_TIME_WARMUP_STEPS:]
    return {"median": float(np.median(t)), "p99": float(np.percentile(t, 99)),
            "max": float(np.max(t))}


# ------------------------------------------------------------------------- of a SimResult
def _pair(result: SimResult, key: str, **kw: Any) -> np.ndarray:
    value = tracking_metrics(result.time_s, result.y_N, result.reference_N, **kw)[key]
    return np.array([np.nan if v is None else v for v in value], dtype=float)


def mean_force_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """Mean measured force per end after ``skip_s``, shape (2,), N."""
    return _pair(result, "mean_force_N", skip_s=skip_s)


def peak_to_peak_force_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """Peak-to-peak measured force per end after ``skip_s``, shape (2,), N."""
    return _pair(result, "peak_to_peak_force_N", skip_s=skip_s)


def rmse_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """RMS of reference minus measured force per end after ``skip_s``, shape (2,), N.

    Parameters
    ----------
    result : SimResult
        A run, e.g. of :func:`~flexmpc.sim.simulate_closed_loop`.
    skip_s : float
        Leading time left out (the samples with ``t >= skip_s`` count), s.

    Returns
    -------
    numpy.ndarray
        ``sqrt(mean((r - y)**2))`` of the inner and the outer end, N, shape (2,).

    Examples
    --------
    >>> import flexmpc
    >>> twin = flexmpc.FlexurePrinterTwin(seed=0)
    >>> pid = flexmpc.make_controller("pid", input_limits_V=twin.input_limits_V)
    >>> run = flexmpc.simulate_closed_loop(twin, pid, flexmpc.StepReference(), seed=1)
    >>> inner_N, outer_N = flexmpc.rmse_N(run, skip_s=1.0)
    """
    return _pair(result, "rmse_N", skip_s=skip_s)


def rmse_true_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """RMS of reference minus the twin's true contact force per end, shape (2,), N (nan if the
    plant does not report it)."""
    if result.true_force_N is None:
        return np.full(2, np.nan)
    return _pair(result, "rmse_true_force_N", skip_s=skip_s, true_force_N=result.true_force_N)


def steady_state_error_N(result: SimResult,
                         window_s: float = STEADY_STATE_WINDOW_S) -> np.ndarray:
    """Mean of reference minus measured force over the last ``window_s`` of the run, (2,), N."""
    return _pair(result, "steady_state_error_N", window_s=window_s)


def max_abs_error_N(result: SimResult, skip_s: float = 0.0) -> np.ndarray:
    """Largest absolute tracking error per end after ``skip_s``, shape (2,), N."""
    return _pair(result, "max_abs_error_N", skip_s=skip_s)


def step_response_metrics(
    result: SimResult, *, min_jump_N: float = STEP_MIN_JUMP_N, lead_s: float = STEP_LEAD_S,
    true_force: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Overshoot (%) and 10-90 % rise time (ms) per end, averaged over the reference's steps
    (the module docstring defines them); ``true_force=True``: of the twin's true contact force
    (all nan where the run has none), the overshoot then ``overshoot_true_force_pct``
    (:func:`step_overshoot_pct`).

    Returns
    -------
    overshoot_pct, rise_time_ms : ndarray, shape (2,)
        nan where the reference has no step (or the response never reached 90 %).
    """
    if true_force and result.true_force_N is None:
        return np.full(2, np.nan), np.full(2, np.nan)
    y = result.true_force_N if true_force else result.y_N
    m = _step_response(np.asarray(result.time_s, dtype=float), np.asarray(y, dtype=float),
                       np.asarray(result.reference_N, dtype=float), min_jump_N=min_jump_N,
                       lead_s=lead_s)
    if true_force:
        over = step_overshoot_pct(result.time_s, result.true_force_N, result.reference_N,
                                  min_jump_N=min_jump_N)
        return over, m["rise_time_ms"]
    return m["overshoot_pct"], m["rise_time_ms"]


def step_response(t_s: np.ndarray, y_N: np.ndarray, r_N: np.ndarray, *,
                  min_jump_N: float = STEP_MIN_JUMP_N, lead_s: float = STEP_LEAD_S
                  ) -> dict[str, Any]:
    """``overshoot_pct``, ``rise_time_ms`` and ``time_to_90_ms`` per end of a record (arrays as
    :func:`tracking_metrics`), JSON-ready; ``None`` where undefined."""
    return jsonable(_step_response(np.asarray(t_s, dtype=float), np.asarray(y_N, dtype=float),
                                   np.asarray(r_N, dtype=float), min_jump_N=min_jump_N,
                                   lead_s=lead_s))


def step_settling(t_s: np.ndarray, y_N: np.ndarray, r_N: np.ndarray, *,
                  min_jump_N: float = STEP_MIN_JUMP_N, lead_s: float = STEP_LEAD_S,
                  band_fraction: float = SETTLE_BAND_FRACTION,
                  band_min_N: float = SETTLE_BAND_MIN_N,
                  filter_s: float = SETTLE_FILTER_S) -> list[dict[str, Any]]:
    """Settling of each step of the reference into its band (definition in the module
    docstring), per end.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times, s, increasing.
    y_N, r_N : ndarray, shape (n, 2)
        Measured and reference forces (inner, outer), N.
    min_jump_N : float
        A jump of the reference between two samples larger than this is a step, N.
    lead_s : float
        A step's segment ends this long before the next step, s.
    band_fraction : float
        Band as a share of the step's size.
    band_min_N : float
        Smallest band, N.
    filter_s : float
        Length of the error's trailing mean, s (0 or one period: the raw error).

    Returns
    -------
    list of dict
        One per step and end, in time order: ``end`` (0 inner, 1 outer), ``time_s`` (of the
        step's first sample), ``jump_N`` (``r1 - r0``), ``band_N``, ``settling_time_s`` (nan if
        the error is outside the band at the segment's last sample).
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y_N, dtype=float).reshape(-1, 2)
    r = np.asarray(r_N, dtype=float).reshape(-1, 2)
    out: list[dict[str, Any]] = []
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    n_f = max(1, int(round(filter_s / dt)))
    for c in range(2):
        ks = np.nonzero(np.abs(np.diff(r[:, c])) > min_jump_N)[0] + 1
        for i, k in enumerate(ks):
            end = (max(k + 1, int(np.searchsorted(t, t[ks[i + 1]] - lead_s - _EDGE_S)))
                   if i + 1 < ks.size else r.shape[0])
            jump = float(r[k, c] - r[k - 1, c])
            band = max(band_fraction * abs(jump), band_min_N)
            e = r[k:end, c] - y[k:end, c]
            csum = np.concatenate([[0.0], np.cumsum(e)])
            i = np.arange(1, e.size + 1)
            e_f = (csum[i] - csum[np.maximum(i - n_f, 0)]) / np.minimum(i, n_f)
            # a non-finite reading is outside every band (and stays in the running sum)
            outside = ~(np.abs(e_f) <= band)
            if not outside.any():
                settle = 0.0
            elif outside[-1]:
                settle = float("nan")
            else:
                last = int(np.nonzero(outside)[0][-1])
                settle = float(t[k + last + 1] - t[k])
            out.append({"end": c, "time_s": float(t[k]), "jump_N": jump, "band_N": band,
                        "settling_time_s": settle})
    out.sort(key=lambda s: (s["time_s"], s["end"]))
    return out


def settles_within(t_s: np.ndarray, y_N: np.ndarray, r_N: np.ndarray, within_s: float, *,
                   min_jump_N: float = STEP_MIN_JUMP_N, lead_s: float = STEP_LEAD_S,
                   band_fraction: float = SETTLE_BAND_FRACTION,
                   band_min_N: float = SETTLE_BAND_MIN_N,
                   filter_s: float = SETTLE_FILTER_S) -> bool:
    """Whether every step of the reference, at both ends, settles into its band within
    ``within_s`` and stays there to the next step (:func:`step_settling`; arrays as there); true
    for a reference without a step."""
    steps = step_settling(t_s, y_N, r_N, min_jump_N=min_jump_N, lead_s=lead_s,
                          band_fraction=band_fraction, band_min_N=band_min_N, filter_s=filter_s)
    return all(s["settling_time_s"] <= within_s + _EDGE_S for s in steps)


def solve_time_us(result: SimResult) -> dict:
    """Controller step time, ``{"median", "p99", "max"}``, microseconds, leaving out the first
    :data:`SOLVE_TIME_WARMUP_STEPS` steps of a longer run."""
    return _solve_time_us(result.solve_time_s)


def status_counts(result: SimResult) -> dict:
    """How many steps ended with each controller status."""
    out: dict[str, int] = {}
    for s in result.status:
        out[s] = out.get(s, 0) + 1
    return out


def summary(result: SimResult, *, skip_s: float = 0.0, window_s: float = STEADY_STATE_WINDOW_S,
            limits_V: np.ndarray | None = None,
            width_curve: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """Every metric of a run, JSON-ready (units in the keys; ``None`` where undefined).

    Keys: those of :func:`tracking_metrics` (with ``rmse_true_force_N`` and
    ``overshoot_true_force_pct`` where the plant reports its true force, and
    ``line_width_deviation_um`` where ``width_curve`` is given too) and of
    :func:`input_metrics`, ``solve_time_us`` {median, p99, max},
    ``status_counts``, ``iterations_mean``, ``cost_mean`` and, for a controller that reports
    it, ``terminal_residual_N`` {median, max}.
    """
    out = tracking_metrics(result.time_s, result.y_N, result.reference_N, skip_s=skip_s,
                           window_s=window_s, true_force_N=result.true_force_N,
                           width_curve=width_curve)
    out["finite"] = out["finite"] and bool(np.all(np.isfinite(result.u_V)))
    out.update(input_metrics(result.time_s, result.u_V, window_s=window_s, limits_V=limits_V))
    costs = np.array([i.cost for i in result.info])
    iters = np.array([i.iterations for i in result.info])
    out.update({
        "solve_time_us": _solve_time_us(result.solve_time_s),
        "status_counts": status_counts(result),
        "iterations_mean": float(np.mean(iters)),
        "cost_mean": float(np.nanmean(costs)) if np.any(np.isfinite(costs)) else None,
    })
    resid = [i.extra.get("terminal_residual_N") for i in result.info]
    if resid and resid[0] is not None:
        out["terminal_residual_N"] = {"median": float(np.median(resid)),
                                      "max": float(np.max(resid))}
    return out
