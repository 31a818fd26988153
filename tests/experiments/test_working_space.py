"""The working space in CI: a small matrix of set points and machines, the staircase on a
stiffer machine, windup recovery, and random staircases that the adaptive NN-MPC must track."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexmpc.control.registry import make_controller
from flexmpc.experiments.sweep import SweepRunner
from flexmpc.experiments.working_space import (
    PLANTS,
    WorkingSpaceConfig,
    assemble,
    moving_mean,
    run_profile,
    tasks,
)
from flexmpc.ident import NarxConfig, identify_on_plant
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.report.working_space import plot_working_space
from flexmpc.sim import simulate_closed_loop
from flexmpc.sim.references import ProfileReference
from tests.conftest import examples

#: Offset-free means this close in the mean of the last 2 s, N.
SSE_BOUND_N = 0.03


@pytest.fixture(scope="module")
def ws_model():
    """The default working-space model (6-20 N, splits up to 4 N), on 20,000 samples."""
    res = identify_on_plant(FlexurePrinterTwin(seed=0), n_samples=20_000, seed=0,
                            config=NarxConfig(restarts=1, seed=0))
    return res.model


def test_small_matrix_is_held_offset_free(ws_model, tmp_path):
    config = WorkingSpaceConfig(
        set_points_N=((6.0, 6.0), (20.0, 20.0), (10.0, 14.0), (14.0, 11.5)),
        plants={"nominal": PLANTS["nominal"], "stiff + soft stamp": PLANTS["stiff + soft stamp"],
                "stamp -30 %": PLANTS["stamp -30 %"]},
        controllers=("adaptive", "pid"), seeds=1, duration_s=6.0, settle_s=3.0)
    with SweepRunner(workers=1) as runner:
        out = assemble(config, runner.run(tasks(config, ws_model, profiles=False)))
    assert not out["errors"]
    for name, plant in out["plants"].items():
        for cell in plant["cells"]:
            a = cell["adaptive"]
            if cell["reachable"]:
                assert np.max(np.abs(a["steady_state_error_N"])) < SSE_BOUND_N, (name, cell)
                assert np.max(a["rmse_N"]) < 0.06, (name, cell)
            # the true contact force is reported beside the measured one
            assert len(a["rmse_true_force_N"]) == 2
    png = plot_working_space(out, tmp_path / "ws.png")
    assert png.stat().st_size > 10_000


def test_staircase_on_a_stiffer_machine_has_no_steady_state_error(ws_model):
    v = run_profile("adaptive", ws_model, "staircase", PLANTS["stiff + soft stamp"], seed=0)
    assert v["max_abs_step_error_N"] < SSE_BOUND_N, v["steps"]


def test_windup_recovery(ws_model):
    v = run_profile("adaptive", ws_model, "windup", seed=0)
    # the 100 ms mean back near 12 N from 1 s after the return (noise alone moves it ~0.03 N)
    assert v["max_dev_after_1s_N"] < 0.05
    assert v["max_abs_command_V"] <= 7.0
    # at the unreachable set point the controller says so every period, never "ok"
    assert set(v["status_counts_high"]) <= {"saturated", "extrapolating"}
    assert v["status_counts_high"].get("saturated", 0) > 0.9 * sum(v["status_counts_high"].values())


@settings(max_examples=examples(4), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.floats(6.5, 19.5), st.floats(-3.5, 3.5), st.floats(1.5, 3.0)),
                min_size=2, max_size=4), st.integers(0, 1000))
def test_random_staircases_never_lose_tracking_for_more_than_1s(ws_model, steps, seed):
    t, v = [], []
    t0 = 0.0
    for level, split, hold in steps:
        inner = level
        outer = float(np.clip(level + split, 6.0, 20.0))
        t += [t0, t0 + hold - 0.01]
        v += [(inner, outer), (inner, outer)]
        t0 += hold
    twin = FlexurePrinterTwin(seed=seed)
    ctrl = make_controller("adaptive", model=ws_model, input_limits_V=twin.input_limits_V)
    res = simulate_closed_loop(twin, ctrl, ProfileReference(np.array(t), np.array(v)), t0,
                               seed=seed, settle_s=1.0)
    big = np.any(np.abs(res.reference_N - res.y_N) > 0.2, axis=1)
    longest, run = 0, 0
    for b in big:
        run = run + 1 if b else 0
        longest = max(longest, run)
    assert longest * twin.control_period_s <= 1.0, (steps, longest)


def test_moving_mean_by_hand():
    x = np.array([[1.0, 0.0], [3.0, 2.0], [5.0, 4.0]])
    mm = moving_mean(x, 2)
    assert np.all(np.isnan(mm[0]))
    assert mm[1:].tolist() == [[2.0, 1.0], [4.0, 3.0]]
