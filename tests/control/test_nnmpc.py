"""NN-MPC variants: configuration, timing convention, refusals, adaptation, closed loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexmpc.checks import check_controller
from flexmpc.control import NNMPC, NNMPCConfig, terminal_constraint_horizon
from flexmpc.control.registry import CONTROLLER_NAMES, default_config, make_controller
from flexmpc.errors import InputError
from flexmpc.narx import NarxWeights
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.sim import ConstantReference, StepReference, simulate_closed_loop
from flexmpc.sim.metrics import rmse_N, steady_state_error_N

MISMATCHED = dataclasses.replace(PlantParams(), flexure_stiffness_N_per_mm=12.0,
                                 stamp_modulus_MPa=1.2)


def run(name, model, *, params=None, duration_s=6.0, level_N=12.0, config=None):
    twin = FlexurePrinterTwin(params or PlantParams(), seed=0)
    ctrl = make_controller(name, model=model, config=config, input_limits_V=twin.input_limits_V)
    return simulate_closed_loop(twin, ctrl, ConstantReference(level_N=level_N), duration_s,
                                seed=0, settle_s=1.0)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_every_registered_controller_passes_check_controller(model, name):
    ctrl = make_controller(name, model=model, u_V=(4.75, 1.0))
    check_controller(ctrl, n_steps=20)


@pytest.mark.parametrize(
    "field, value",
    [("prediction_horizon_steps", 0), ("control_horizon_steps", 9), ("move_weight", -1.0),
     ("solver", "newton"), ("iterations", 0), ("learning_rate", -0.1), ("bias_gain", 3.0),
     ("disturbance_model", "state"), ("delay_steps", 2), ("input_limits_V", ((1, 0), (0, 1))),
     ("model_input_margin", -0.5)],
)
def test_bad_settings_are_refused_naming_the_setting(field, value):
    with pytest.raises(InputError, match=field):
        NNMPCConfig(**{field: value})


def test_unknown_config_key_is_refused(model):
    with pytest.raises(InputError, match="bias_gian"):
        make_controller("adaptive", model=model, config={"bias_gian": 0.2})


def test_a_loop_period_other_than_the_models_is_refused_naming_both(model):
    assert model.sample_period_s == pytest.approx(0.01)
    with pytest.raises(InputError, match=r"0\.01 s.*0\.005 s"):
        make_controller("adaptive", model=model, control_period_s=0.005)
    ctrl = make_controller("adaptive", model=model, control_period_s=0.01)
    assert ctrl.sample_period_s == pytest.approx(0.01)
    fast = FlexurePrinterTwin(dataclasses.replace(PlantParams(), control_period_s=0.005), seed=0)
    with pytest.raises(InputError, match=r"0\.01 s.*0\.005 s"):
        simulate_closed_loop(fast, ctrl, ConstantReference(level_N=12.0), 0.1, seed=0)


def test_model_controllers_need_a_model():
    with pytest.raises(InputError, match="needs model"):
        make_controller("adaptive")


@pytest.mark.parametrize("bad", [np.array([np.nan, 12.0]), np.array([12.0, np.inf]),
                                 np.zeros(3), np.zeros((2, 2)), "12"])
def test_bad_measurements_raise_input_error(model, bad):
    ctrl = make_controller("adaptive", model=model)
    with pytest.raises(InputError, match="y_measured"):
        ctrl.step(bad, np.full((7, 2), 12.0))


def test_short_or_nonfinite_preview_is_refused(model):
    ctrl = make_controller("adaptive", model=model)
    with pytest.raises(InputError, match="reference_future"):
        ctrl.step(np.array([12.0, 12.0]), np.full((3, 2), 12.0))
    with pytest.raises(InputError, match="reference_future"):
        ctrl.step(np.array([12.0, 12.0]), np.full((7, 2), np.nan))


def test_terminal_constraint_horizon_is_proposition_2():
    assert terminal_constraint_horizon(2, 2, 2, 7) == 3
    assert terminal_constraint_horizon(1, 4, 5, 5) == 5


#: How nearly the terminal constraint (14) must hold in closed loop: |r - y_hat| over the N_c
#: constrained rows, N (measured about 0.0015 N median, 0.0045 N worst, at 11-14 N).
TERMINAL_TOLERANCE_N = 0.01


@pytest.mark.parametrize("level_N", [11.0, 14.0])
def test_terminal_variant_meets_constraint_14_in_closed_loop(model, level_N):
    twin = FlexurePrinterTwin(seed=0)
    ctrl = make_controller("adaptive-terminal", model=model, input_limits_V=twin.input_limits_V)
    assert ctrl.preview_steps == 7 + 3
    res = simulate_closed_loop(twin, ctrl, ConstantReference(level_N=level_N), 1.0, seed=0,
                               settle_s=1.0)
    resid = np.array([i.extra["terminal_residual_N"] for i in res.info])
    assert np.all(np.isfinite(resid))
    assert np.max(resid) < TERMINAL_TOLERANCE_N


def test_delay_one_applies_the_command_decided_one_period_earlier(model):
    cfg = dataclasses.replace(default_config("nnmpc"), delay_steps=1)
    ctrl = NNMPC(model, cfg)
    ctrl.reset(np.full((4, 2), 12.0), np.tile([4.6, 1.0], (4, 1)))
    u0 = ctrl.step(np.array([12.0, 12.0]), np.full((7, 2), 13.0))
    np.testing.assert_allclose(u0, [4.6, 1.0])  # decided before the first step
    decided = ctrl.plan_V[0]
    u1 = ctrl.step(np.array([12.1, 12.1]), np.full((7, 2), 13.0))
    np.testing.assert_allclose(u1, decided)


def test_delay_zero_plan_starts_with_the_returned_command(model):
    ctrl = make_controller("nnmpc", model=model)
    ctrl.reset(np.full((4, 2), 12.0), np.tile([4.6, 1.0], (4, 1)))
    u = ctrl.step(np.array([12.0, 12.0]), np.full((7, 2), 13.0))
    np.testing.assert_allclose(u, ctrl.plan_V[0])
    assert u[0] > 4.6  # more force wanted: more inner voltage


def test_output_bias_update_is_algorithm_1_line_12(model):
    ctrl = make_controller("adaptive-paper", model=model)
    ctrl.reset(np.full((4, 2), 12.0), np.tile([4.6, 1.0], (4, 1)))
    ctrl.step(np.array([12.0, 12.0]), np.full((7, 2), 12.0))
    pred = ctrl.last_info.prediction_N
    b_before = ctrl.output_bias
    y_next = pred + np.array([0.4, -0.2])
    ctrl.step(y_next, np.full((7, 2), 12.0))
    w = ctrl.weights
    np.testing.assert_allclose(ctrl.output_bias - b_before, w.scale_y(y_next) - w.scale_y(pred),
                               atol=1e-12)


def test_static_controller_never_changes_its_model(model):
    res = run("nnmpc", model, duration_s=1.0)
    b2 = NarxWeights.from_model(model).b2
    for info in res.info:
        np.testing.assert_array_equal(info.output_bias, b2)


def test_adaptive_holds_12_N_on_the_nominal_twin(model):
    res = run("adaptive", model, duration_s=10.0)
    assert np.all(rmse_N(res) <= 0.075)
    assert np.all(np.abs(steady_state_error_N(res)) < 0.03)
    assert set(res.status) == {"ok"}


def test_adaptive_removes_the_offset_that_static_nnmpc_leaves_under_mismatch(model):
    adaptive = run("adaptive", model, params=MISMATCHED)
    static = run("nnmpc", model, params=MISMATCHED)
    assert np.all(np.abs(steady_state_error_N(adaptive)) < 0.03)
    assert np.max(np.abs(steady_state_error_N(static))) > 0.2
    assert np.all(rmse_N(adaptive) < 0.075)


def one_step_rmse_N(weights: NarxWeights, u_V: np.ndarray, y_N: np.ndarray) -> float:
    us, ys = weights.scale_u(u_V), weights.scale_y(y_N)
    x = np.hstack([ys[1:-1], ys[:-2], us[1:-1], us[:-2]])
    err = weights.unscale_y(weights.predict_scaled(x)) - y_N[2:]
    return float(np.sqrt(np.mean(err**2)))


def test_full_online_update_forgets_the_model_and_tracks_worse(model):
    from flexmpc.ident import excitation_data
    from flexmpc.sim import StepReference

    twin = FlexurePrinterTwin(seed=0)
    # against the adaptive NN-MPC of the same cost (4) (adaptive's own cost also hedges one
    # period of extra delay, which costs it step RMSE at the design delay)
    ctrls = {n: make_controller(n, model=model, input_limits_V=twin.input_limits_V)
             for n in ("full-update", "adaptive-gd")}
    rmse = {}
    for n, ctrl in ctrls.items():
        res = simulate_closed_loop(FlexurePrinterTwin(seed=0), ctrl, StepReference(), seed=0,
                                   settle_s=1.0)
        rmse[n] = float(np.mean(rmse_N(res)))
    data = excitation_data(FlexurePrinterTwin(seed=5), n_samples=2000, seed=5)
    before = one_step_rmse_N(NarxWeights.from_model(model), data.u, data.y)
    after = one_step_rmse_N(ctrls["full-update"].current_weights, data.u, data.y)
    assert after > 1.2 * before, (before, after)
    assert rmse["full-update"] > rmse["adaptive-gd"]


#: ``adaptive``'s cost without its delay-margin terms: the cost (4) of ``adaptive-gd``.
PLAIN_COST = {"move_weight": 0.1, "late_weight": 0.0}


@pytest.mark.parametrize(("gd_name", "gn_name", "gn_config"),
                         [("adaptive-gd", "adaptive", PLAIN_COST), ("nnmpc", "nnmpc-gn", None)])
def test_gauss_newton_reaches_gradient_descent_cost_in_fewer_iterations(model, gd_name, gn_name,
                                                                        gn_config):
    gd = run(gd_name, model, duration_s=2.0)
    gn = run(gn_name, model, duration_s=2.0, config=gn_config)
    n_gn = np.mean([i.iterations for i in gn.info])
    n_gd = np.mean([i.iterations for i in gd.info])
    assert n_gn < 10
    assert n_gd > 3 * n_gn, (n_gd, n_gn)  # gradient descent needs many more iterations
    np.testing.assert_allclose(rmse_N(gn), rmse_N(gd), atol=0.01)


def test_registry_pairs_gradient_descent_with_gauss_newton():
    """``adaptive`` is ``adaptive-gd`` solved by Gauss-Newton over two delays (its delay
    margin), ``nnmpc-gn`` is ``nnmpc`` solved by Gauss-Newton."""
    from flexmpc.control.registry import DELAY_MARGIN

    solver_fields = {"solver", "iterations", "tolerance", "line_search"}
    for gd_name, gn_name, extra in (("adaptive-gd", "adaptive", set(DELAY_MARGIN)),
                                    ("nnmpc", "nnmpc-gn", set())):
        gd, gn = default_config(gd_name), default_config(gn_name)
        assert (gd.solver, gd.iterations) == ("gd", 100)
        assert gn.solver == "gn"
        same = solver_fields | extra
        assert dataclasses.replace(gn, **{f: getattr(gd, f) for f in same}) == gd
    assert default_config("adaptive").late_weight > 0.0
    assert default_config("nnmpc-gn").late_weight == 0.0
    assert default_config("nnmpc-gn").bias_gain == 0.0
    paper = default_config("adaptive-paper")
    assert (paper.solver, paper.bias_gain, paper.disturbance_model) == ("gd", 1.0, "output")
    for name in ("adaptive-terminal", "robust"):
        assert default_config(name).solver == "gd"


@pytest.mark.parametrize("name", ["adaptive", "adaptive-gd"])
def test_recorded_problem_reproduces_the_step(model, name):
    from flexmpc.control import kernels as K
    from flexmpc.control.problem import GN_INITIAL_DAMPING

    ctrl = make_controller(name, model=model)
    c = ctrl.config
    ctrl.record_problems = True
    ctrl.reset(np.full((4, 2), 12.0), np.tile([4.6, 1.0], (4, 1)))
    ctrl.step(np.array([12.0, 12.0]), np.full((7, 2), 12.5))
    pb = ctrl.last_problem
    U = pb.U0.copy()
    ws = K.Workspace(*pb.sizes)
    a = (*pb.model_args(), U, *pb.cost_args())
    if c.solver == "gn":
        cost, _ = K.solve_gn_two_delays(
            *a, c.iterations, GN_INITIAL_DAMPING, c.tolerance, ws.x, ws.hid, ws.dlt, ws.ypred,
            ws.sens, ws.dx, ws.a, ws.jtj, ws.jtj_d, ws.jtr, ws.step, ws.trial, *pb.late_args(),
            ws.x_late, ws.hid_late, ws.dlt_late, ws.ypred_late, ws.sens_late)
    elif c.line_search:
        from flexmpc.control.problem import ARMIJO_MAX_BACKTRACKS, ARMIJO_SUFFICIENT_DECREASE

        cost, _ = K.solve_gd_armijo(*a, c.iterations, ctrl.eta, c.tolerance,
                                    ARMIJO_MAX_BACKTRACKS, ARMIJO_SUFFICIENT_DECREASE, ws.grad,
                                    ws.trial, ws.x, ws.hid, ws.dlt, ws.gy, ws.ypred)
    else:
        cost, _ = K.solve_gd(*a, c.iterations, ctrl.eta, c.tolerance, ws.grad, ws.x, ws.hid,
                             ws.dlt, ws.gy, ws.ypred)
    assert cost == pytest.approx(ctrl.last_info.cost, rel=1e-12)


def test_late_scenario_rows_follow_the_command_history(model):
    """Each period the late scenario sees the inputs one period older than the nominal one:
    ``u(k-2), ...`` as its history and ``u(k-1)`` as its first fixed input."""
    ctrl = make_controller("adaptive", model=model)
    ctrl.record_problems = True
    n_u = NarxWeights.from_model(model).n_u
    ctrl.reset(np.full((6, 2), 12.0), np.array([[4.5, 1.0], [4.55, 1.0], [4.6, 1.05],
                                                [4.62, 1.0], [4.64, 1.02], [4.66, 1.01]]))
    for level in (12.0, 12.2, 12.4, 12.3):
        ctrl.step(np.array([level, level]), np.full((7, 2), 12.5))
        pb = ctrl.last_problem
        u_hist_b, u_fix_b, n_fix_b, omega = pb.late_args()
        assert (n_fix_b, omega) == (pb.n_fix + 1, ctrl.config.late_weight)
        np.testing.assert_array_equal(u_hist_b[:n_u - 1], pb.u_hist[1:])
        np.testing.assert_array_equal(u_fix_b[0], pb.u_hist[0])
    # the oldest row of the late history is the command n_u + 1 periods back
    assert np.all(np.isfinite(u_hist_b))


def test_late_weight_needs_gauss_newton():
    with pytest.raises(InputError, match="late_weight.*gn"):
        NNMPCConfig(late_weight=0.5, solver="gd")
    with pytest.raises(InputError, match="late_weight"):
        NNMPCConfig(late_weight=-1.0, solver="gn")


@pytest.mark.slow
def test_adaptive_one_print_roller_revolution_at_12_N(model):
    """Fig. 12: 12 N for one revolution of the print roller at 1 mm/s (about 170 s)."""
    res = run("adaptive", model, duration_s=170.0)
    assert np.all(rmse_N(res) <= 0.075)
    assert np.all(np.abs(steady_state_error_N(res)) < 0.03)


def test_adaptive_holds_unequal_ends_inside_the_identified_region(model):
    res = run("adaptive", model, level_N=(11.0, 14.0), duration_s=5.0)
    assert np.all(rmse_N(res) <= 0.075)
    assert np.all(np.abs(steady_state_error_N(res)) < 0.03)


def test_input_disturbance_estimate_converges_to_the_mismatch(model):
    res = run("adaptive", model, params=MISMATCHED, duration_s=5.0)
    d_end = np.array(res.info[-1].extra["input_disturbance_V"])
    d_mid = np.array(res.info[-200].extra["input_disturbance_V"])
    np.testing.assert_allclose(d_end, d_mid, atol=0.02)  # settled
    assert np.max(np.abs(d_end)) > 0.1  # the mismatch is about 0.4 V on the inner end


#: The nominal twin and six that differ from the model: each part of the mismatch alone, both
#: (Fig. 8), and a misaligned roller.  (The ``calibrated`` signal chain is a mismatch of the
#: dynamics, which a model identified on the fast twin does not describe: there the loop of
#: ``adaptive-paper`` limit-cycles although every period's step still lowers the cost; its
#: runs use a model identified on that chain, docs/reproduce.md.)
DIVERGENCE_PLANTS = {
    "nominal": PlantParams(),
    "flexure+20%": dataclasses.replace(PlantParams(), flexure_stiffness_N_per_mm=12.0),
    "flexure-20%": dataclasses.replace(PlantParams(), flexure_stiffness_N_per_mm=8.0),
    "stamp+30%": dataclasses.replace(PlantParams(), stamp_modulus_MPa=1.95),
    "stamp-30%": dataclasses.replace(PlantParams(), stamp_modulus_MPa=1.05),
    "fig8-mismatch": MISMATCHED,
    "misaligned+0.1mm": dataclasses.replace(
        PlantParams(), misalignment_mm=tuple(v + 0.1 for v in PlantParams().misalignment_mm)),
}


class _ProblemRecorder:
    """A controller that keeps each period's optimisation problem and cost of the one it wraps."""

    def __init__(self, ctrl):
        self._ctrl = ctrl
        ctrl.record_problems = True
        self.problems, self.costs = [], []

    def __getattr__(self, name):
        return getattr(self._ctrl, name)

    def step(self, *args, **kwargs):
        u = self._ctrl.step(*args, **kwargs)
        self.problems.append(self._ctrl.last_problem)
        self.costs.append(self._ctrl.last_info.cost)
        return u


@pytest.mark.parametrize("name", ["adaptive-gd", "adaptive-paper"])
@pytest.mark.parametrize("plant", list(DIVERGENCE_PLANTS))
def test_paper_gradient_descent_never_diverges(model, name, plant):
    """The paper's optimiser with a step stable for the local curvature (Armijo), on the nominal
    and six mismatched twins, seeds 0-4: in every period the cost reached is at most the cost
    of the plan it started from, and the loop comes to rest by the Table II criterion (the
    fixed step diverged to a limit cycle between the input limits on the mismatched plant,
    6.2 N RMSE; docs/control.md)."""
    from flexmpc.control import kernels_ref as R
    from flexmpc.experiments.table2 import instability_reasons
    from flexmpc.sim.metrics import summary

    assert default_config(name).line_search
    for seed in range(5):
        twin = FlexurePrinterTwin(DIVERGENCE_PLANTS[plant], seed=seed)
        ctrl = _ProblemRecorder(make_controller(name, model=model,
                                                input_limits_V=twin.input_limits_V))
        ref = StepReference(levels_N=(12.0, 13.0), hold_s=1.5)
        res = simulate_closed_loop(twin, ctrl, ref, 3.0, seed=seed)
        for k in range(5, len(ctrl.problems), 25):
            pb, cost = ctrl.problems[k], ctrl.costs[k]
            U0 = np.clip(pb.U0, pb.u_lo, pb.u_hi)
            c0 = R.cost_ref(*pb.model_args(), U0, pb.target, pb.weight, pb.lam, pb.u_prev)
            assert np.isfinite(cost) and cost <= c0 + 1e-12, (plant, seed, k)
        run = summary(res, window_s=1.0, limits_V=twin.input_limits_V)
        assert instability_reasons(run) == [], (plant, seed, instability_reasons(run))
