"""The true force's per-step overshoot and the line-width deviation: one definition each
(:func:`flexmpc.sim.metrics.step_overshoot_pct`, :func:`~flexmpc.sim.metrics.line_width_deviation_um`)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.control import ControllerInfo
from flexmpc.errors import InputError
from flexmpc.sim import SimResult
from flexmpc.sim.metrics import (
    OVERSHOOT_WINDOW_S,
    line_width_deviation_um,
    step_overshoot_pct,
    step_overshoots,
    step_response_metrics,
    summary,
)
from tests.conftest import examples

DT_S = 0.01

# a reference of held levels: each level in N, held for a number of periods
levels = st.lists(st.floats(2.0, 30.0), min_size=2, max_size=5)
holds = st.lists(st.integers(20, 250), min_size=5, max_size=5)


def _staircase(level_list, hold_list):
    """Reference (n, 2) of the levels, each held its periods (the same at both ends)."""
    r = np.concatenate([np.full(h, v) for v, h in zip(level_list, hold_list, strict=False)])
    return np.column_stack([r, r])


def _distinct(level_list):
    """The levels, each at least 1 N from the one before (every change is a step)."""
    out = [level_list[0]]
    for v in level_list[1:]:
        out.append(v if abs(v - out[-1]) >= 1.0 else out[-1] + 1.0)
    return out


@settings(max_examples=examples(40), deadline=None)
@given(levels, holds, st.floats(0.02, 1.0))
def test_a_first_order_response_never_overshoots(level_list, hold_list, alpha):
    # each level held until the lag has come within 1 N of it: a response still on its way
    # from the level before is past a new level in the new step's direction when the steps
    # turn back (6 -> 2 -> 3 N, 20 periods each at alpha 0.0625: 3.1 N when the set point
    # rises to 3), which the metric rightly counts
    distinct = _distinct(level_list)
    span = max(distinct) - min(distinct)
    settle = int(np.ceil(np.log(1.0 / span) / np.log(1.0 - alpha))) + 1 if alpha < 1 else 1
    r = _staircase(distinct, [max(h, settle) for h in hold_list])
    f = np.empty_like(r)
    f[0] = r[0]
    for k in range(1, r.shape[0]):  # the discrete first-order lag: never passes its target
        f[k] = f[k - 1] + alpha * (r[k] - f[k - 1])
    t = np.arange(r.shape[0]) * DT_S
    steps = step_overshoots(t, f, r)
    assert len(steps) == 2 * (len(level_list) - 1)
    assert all(s["overshoot_pct"] == 0.0 for s in steps)
    np.testing.assert_array_equal(step_overshoot_pct(t, f, r), [0.0, 0.0])


@settings(max_examples=examples(40), deadline=None)
@given(st.floats(2.0, 25.0), st.floats(0.6, 8.0), st.booleans(), st.floats(0.0, 2.0),
       st.integers(0, 99), st.floats(0.0, 5.0))
def test_a_known_peak_gives_its_overshoot_in_the_steps_direction(r0, size, down, peak_frac,
                                                                  at, late_frac):
    # the force reaches the new level at the step and passes it once, by peak_frac of the
    # step, `at` periods after it (within 1 s); later than 1 s it passes it by late_frac, and
    # in the wrong direction (back toward the old level) by 0.5 of the step: neither counts
    sign = -1.0 if down else 1.0
    r1 = r0 + sign * size
    n = 300
    k = 50
    r = np.full((n, 2), r0)
    r[k:] = r1
    f = r.copy()
    f[k + at, 0] = r1 + sign * peak_frac * size
    f[k + at, 1] = r1 - sign * 0.5 * size  # the outer end: only the wrong direction
    f[k + int(round(OVERSHOOT_WINDOW_S / DT_S)) + 5, :] = r1 + sign * late_frac * size
    t = np.arange(n) * DT_S
    over = step_overshoot_pct(t, f, r)
    np.testing.assert_allclose(over, [100.0 * peak_frac, 0.0], atol=1e-9)
    # the mirror image (every force negated) is the same step the other way: the same figure
    np.testing.assert_allclose(step_overshoot_pct(t, -f, -r), over, atol=1e-9)


def test_a_down_steps_undershoot_counts_as_its_overshoot():
    t = np.arange(300) * DT_S
    r = np.full((300, 2), 14.0)
    r[100:] = 12.0  # down by 2 N
    f = r.copy()
    f[110, 0] = 11.5   # 0.5 N below the new level: 25 %
    f[110, 1] = 13.0   # between the levels: no overshoot
    np.testing.assert_allclose(step_overshoot_pct(t, f, r), [25.0, 0.0])
    (inner, outer) = step_overshoots(t, f, r)
    assert inner["jump_N"] == pytest.approx(-2.0) and inner["time_s"] == pytest.approx(1.0)


@settings(max_examples=examples(30), deadline=None)
@given(st.integers(5, 99), st.floats(0.0, 3.0))
def test_a_step_shorter_than_the_window_ends_at_the_next_step(hold, peak_frac):
    # 12 -> 14 N, held `hold` periods (< 1 s), then 14 -> 11 N; the force follows each level
    # exactly but for two samples after the second step: 16 N, 2 N past the first step's new
    # level yet after that step's window ended (at the second step), and 11 N less peak_frac
    # of the 3 N down-step, the second step's undershoot
    n = 50 + hold + 200
    r = np.full((n, 2), 12.0)
    r[50:50 + hold] = 14.0
    r[50 + hold:] = 11.0
    f = r.copy()
    f[50 + hold + 1] = 16.0
    f[50 + hold + 3] = 11.0 - peak_frac * 3.0
    t = np.arange(n) * DT_S
    first, _, second, _ = step_overshoots(t, f, r)
    assert first["overshoot_pct"] == 0.0
    assert second["overshoot_pct"] == pytest.approx(100.0 * peak_frac)
    np.testing.assert_allclose(step_overshoot_pct(t, f, r), 50.0 * peak_frac, atol=1e-9)


def test_no_step_and_a_non_finite_force_are_undefined():
    t = np.arange(200) * DT_S
    r = np.full((200, 2), 12.0)
    assert np.all(np.isnan(step_overshoot_pct(t, r, r)))
    r[100:] = 14.0
    f = r.copy()
    f[120, 1] = np.nan
    over = step_overshoot_pct(t, f, r)
    assert over[0] == 0.0 and np.isnan(over[1])


def test_the_true_force_overshoot_is_the_one_reported():
    n = 300
    r = np.full((n, 2), 10.0)
    r[100:] = 12.0
    y = r.copy()
    true = r.copy()
    true[105] = 12.6      # 30 % within the first second
    true[250] = 13.0      # 50 % later than 1 s after the step: not counted
    info = tuple(ControllerInfo(solve_time_s=1e-5) for _ in range(n))
    res = SimResult(np.arange(n) * DT_S, y, np.zeros((n, 2)), r, true, info)
    assert summary(res)["overshoot_true_force_pct"] == pytest.approx([30.0, 30.0])
    np.testing.assert_allclose(step_response_metrics(res, true_force=True)[0], 30.0)
    # the measured force's figure (Table III's) keeps its own window, to the next step
    np.testing.assert_allclose(step_response_metrics(res)[0], 0.0)


@pytest.mark.parametrize("bad", [
    {"f_N": np.zeros((10, 3))}, {"r_N": np.zeros((9, 2))}, {"within_s": 0.0},
    {"within_s": float("nan")}, {"within_s": "1"},
])
def test_bad_input_names_the_argument(bad):
    args = {"t_s": np.arange(10) * DT_S, "f_N": np.zeros((10, 2)), "r_N": np.zeros((10, 2))}
    args.update(bad)
    with pytest.raises(InputError, match=next(iter(bad))):
        step_overshoot_pct(**args)


# ------------------------------------------------------------------------- line width
@settings(max_examples=examples(40), deadline=None)
@given(st.floats(40.0, 50.0), st.floats(0.01, 0.5), st.floats(-2.0, 2.0), st.floats(0.0, 1.0),
       st.integers(0, 2**31 - 1))
def test_a_linear_width_curve_gives_its_slope_times_the_force_rms(w0, slope, offset, ripple,
                                                                    seed):
    # w = w0 + slope F on 0-40 N: the width deviation is slope times the RMS force error
    rng = np.random.default_rng(seed)
    n = 400
    t = np.arange(n) * DT_S
    r = np.column_stack([np.full(n, 12.0), np.full(n, 15.0)])
    f = r + offset + ripple * rng.standard_normal((n, 2))
    curve = (np.array([0.0, 40.0]), w0 + slope * np.array([0.0, 40.0]))
    dev = line_width_deviation_um(t, f, r, curve, skip_s=1.0)
    err = (f - r)[100:]
    np.testing.assert_allclose(dev, slope * np.sqrt(np.mean(err**2, axis=0)), rtol=1e-9,
                               atol=1e-9)
    np.testing.assert_allclose(line_width_deviation_um(t, r, r, curve), [0.0, 0.0])


def test_the_width_deviation_is_in_the_summary_with_a_curve():
    n = 200
    r = np.full((n, 2), 15.0)
    true = r + 1.0
    info = tuple(ControllerInfo(solve_time_s=1e-5) for _ in range(n))
    res = SimResult(np.arange(n) * DT_S, r, np.zeros((n, 2)), r, true, info)
    curve = (np.array([10.0, 20.0]), np.array([44.0, 46.0]))  # 0.2 um per N
    assert summary(res, width_curve=curve)["line_width_deviation_um"] == pytest.approx([0.2, 0.2])
    assert "line_width_deviation_um" not in summary(res)


@pytest.mark.parametrize("curve", [
    (np.array([1.0]), np.array([45.0])),
    (np.array([2.0, 1.0]), np.array([45.0, 46.0])),
    (np.array([1.0, 2.0]), np.array([45.0, np.nan])),
    (np.array([1.0, 2.0, 3.0]), np.array([45.0, 46.0])),
])
def test_a_bad_width_curve_is_refused(curve):
    t = np.arange(10) * DT_S
    with pytest.raises(InputError, match="width_curve"):
        line_width_deviation_um(t, np.zeros((10, 2)), np.zeros((10, 2)), curve)
