"""The adaptive NN-MPC over the working space, beyond the model's identification box: offset
free where the actuators reach, every plan within the limits, no windup while saturated, and an
honest status."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexmpc.control import kernels as K
from flexmpc.control.registry import make_controller
from flexmpc.narx import NarxWeights
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import ConstantReference, simulate_closed_loop
from flexmpc.sim.metrics import steady_state_error_N
from flexmpc.sim.references import StepReference
from tests.conftest import examples

#: Steady-state error the adaptive controller must reach wherever the actuators can, N
#: (issue 10: |error| < 0.03 N over the last 2 s).
OFFSET_FREE_N = 0.03
LIMITS_V = np.array([[0.0, 7.0], [-3.0, 4.0]])  # the twin's command limits


def _closed_loop(model, reference, duration_s, *, name="adaptive", settle_s=2.0):
    twin = FlexurePrinterTwin(seed=0)
    ctrl = make_controller(name, model=model, input_limits_V=twin.input_limits_V,
                           control_period_s=twin.control_period_s)
    return simulate_closed_loop(twin, ctrl, reference, duration_s, seed=0, settle_s=settle_s)


@pytest.mark.parametrize("level_N", [8.0, 18.0, (10.0, 15.0)],
                         ids=["8N", "18N", "10-15N"])
def test_offset_free_beyond_the_identification_box(model, level_N):
    """The test model's box (paper's command box) maps to about 9-17 N: 8 N, 18 N and the
    unequal pair lie beyond it, and each is held.  At 8 and 18 N the measured forces the
    network reads lie beyond its box, so it extrapolates and says so; the unequal pair needs
    commands beyond the box while its forces are inside it, so the output bias carries what
    the input offset cannot (the network's inputs stay in its box)."""
    res = _closed_loop(model, ConstantReference(level_N=level_N), 6.0)
    err = steady_state_error_N(res)
    assert np.all(np.abs(err) < OFFSET_FREE_N), err
    statuses = Counter(i.status for i in res.info)
    if isinstance(level_N, float):
        assert set(statuses) == {"extrapolating"}, statuses  # beyond the box: never "ok"
    else:
        assert "saturated" not in statuses, statuses
        # against the identified bias (the record starts after the settling, when the bias
        # has already moved)
        identified = NarxWeights.from_model(model).b2
        assert np.max(np.abs(res.info[-1].output_bias - identified)) > 0.01


def test_status_says_extrapolating_and_saturated_and_never_ok_then(model):
    res = _closed_loop(model, ConstantReference(level_N=7.0), 1.0)
    assert all(i.status == "extrapolating" for i in res.info[-50:])
    res = _closed_loop(model, ConstantReference(level_N=40.0), 2.0, settle_s=0.0)
    u_hi = LIMITS_V[:, 1]
    for u, info in zip(res.u_V, res.info, strict=True):
        if np.any(u >= u_hi - 1e-9):
            assert info.status == "saturated"
    assert Counter(i.status for i in res.info[-100:]) == {"saturated": 100}


def test_no_windup_while_saturated_and_recovery_to_12_N(model):
    """20 s at an unreachable 40 N, then 12 N: the disturbance estimate does not grow while the
    commands sit at their limits, and from 1 s after the return the 100 ms moving mean of the
    measured force is within 0.03 N of 12 N."""
    ref = StepReference(levels_N=(40.0, 12.0), hold_s=20.0)
    res = _closed_loop(model, ref, 26.0, settle_s=0.0)
    d = np.array([i.extra["input_disturbance_V"] for i in res.info])
    sat = np.array([i.status == "saturated" for i in res.info])
    assert sat[200:1990].all()  # the last periods already see the return in their preview
    first = np.argmax(sat)
    # never growing in magnitude while saturated
    growth = np.diff(np.abs(d[first:1990]), axis=0)
    assert np.all(growth <= 1e-12), float(growth.max())
    y = res.y_N
    mean = np.column_stack([np.convolve(y[:, c], np.ones(10) / 10, mode="valid")
                            for c in range(2)])
    t_end = (np.arange(mean.shape[0]) + 9) * 0.01
    dev = np.abs(mean[t_end >= 21.0] - 12.0)
    assert dev.max() < 0.03, dev.max(axis=0)


@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10_000), name=st.sampled_from(["adaptive", "adaptive-gd",
                                                           "nnmpc-gn"]))
def test_every_plan_is_within_the_command_limits(model, seed, name):
    rng = np.random.default_rng(seed)
    ctrl = make_controller(name, model=model, input_limits_V=tuple(map(tuple, LIMITS_V)))
    y_past = rng.uniform(2.0, 26.0, (4, 2))
    u_past = rng.uniform(LIMITS_V[:, 0], LIMITS_V[:, 1], (4, 2))
    ctrl.reset(y_past, u_past)
    for _ in range(4):
        r = rng.uniform(4.0, 30.0, (ctrl.preview_steps, 2))
        u = ctrl.step(rng.uniform(2.0, 26.0, 2), r)
        assert np.all(u >= LIMITS_V[:, 0] - 1e-9) and np.all(u <= LIMITS_V[:, 1] + 1e-9)
        plan = ctrl.plan_V
        assert np.all(plan >= LIMITS_V[:, 0] - 1e-9) and np.all(plan <= LIMITS_V[:, 1] + 1e-9)


@settings(max_examples=examples(60), deadline=None)
@given(seed=st.integers(0, 10_000), start=st.floats(1.0, 20.0))
def test_gauss_newton_never_keeps_an_infeasible_plan(seed, start):
    """A plan that starts outside the box (a shifted warm start, a changed offset) is projected
    onto it before the first step, so the solver cannot stall on it."""
    rng = np.random.default_rng(seed)
    w = NarxWeights.random(rng)
    ws = K.Workspace(w.hidden, 2, 2, 7, 2)
    lo, hi = np.array([-1.0, -0.8]), np.array([0.9, 1.2])
    U = rng.uniform(-start, start, (2, 2))
    args = (w.w1, w.b1, w.w2, w.b2, rng.uniform(-1, 1, (2, 2)), rng.uniform(-1, 1, (2, 2)),
            rng.uniform(-1, 1, (1, 2)), 0, 1.25)
    K.solve_gn(*args, U, rng.uniform(-1.5, 1.5, (7, 2)), np.ones((7, 2)), 0.1,
               rng.uniform(-1, 1, 2), lo, hi, 10, 1e-3, 1e-6, ws.x, ws.hid, ws.dlt, ws.ypred,
               ws.sens, ws.dx, ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step, ws.trial)
    assert np.all(U >= lo) and np.all(U <= hi)
