"""The exported C step, compiled with the system C compiler, equals the Python controller."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexmpc.cli import main
from flexmpc.codegen import CompiledStep, check_exportable, find_compiler, generate_c, write_c
from flexmpc.control.registry import DELAY_MARGIN, make_controller, paper_cost_overrides
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import StepReference
from tests.conftest import examples

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler on this machine")

#: 100 s of steps between 11 and 14 N (5 s per level), for 10,000 periods of 10 ms.
LONG_STEPS = StepReference(levels_N=(12.0, 14.0, 11.0, 13.0, 12.0) * 4, hold_s=5.0)


#: Beyond the paper-box model's identification box: 7 and 19 N, an unreachable 40 N (commands at
#: their limits: the anti-windup), unequal ends, and back to 12 N; 3 s each.
BEYOND_THE_BOX = StepReference(
    levels_N=((7.0, 7.0), (19.0, 19.0), (40.0, 40.0), (10.0, 15.0), (12.0, 12.0)), hold_s=3.0)

#: ``adaptive`` over two delays (``solve_gn_two_delays``), its default: the cost also scores
#: the plan with every command one period late.
LATE = dict(DELAY_MARGIN)
#: ``adaptive`` on the paper's cost (4): plain Gauss-Newton, one delay.
PLAIN = paper_cost_overrides("adaptive")

#: The closed-loop variants held equal longest: the default (Gauss-Newton over two delays), the
#: paper's gradient descent (with the line search) and plain Gauss-Newton.
MAIN_VARIANTS = pytest.mark.parametrize(("name", "config"), [
    ("adaptive", None), ("adaptive-gd", None), ("adaptive", PLAIN),
], ids=["adaptive", "adaptive-gd", "adaptive-plain-gn"])


def closed_loops(model, name: str, n: int, config: dict | None = None, *, seed: int = 0,
                 reference=LONG_STEPS):
    """The Python controller and the C step, each in its own closed loop on a twin of the same
    seed; yields per period (u_python, u_c, bias python, bias c)."""
    tw_py, tw_c = FlexurePrinterTwin(seed=seed), FlexurePrinterTwin(seed=seed)
    py = make_controller(name, model=model, config=config, input_limits_V=tw_py.input_limits_V)
    cs = CompiledStep(py)
    y_py, y_c = tw_py.reset(seed=seed), tw_c.reset(seed=seed)
    u0 = tw_py.initial_command_V
    py.reset(np.tile(y_py, (4, 1)), np.tile(u0, (4, 1)))
    cs.reset(np.tile(y_c, (4, 1)), np.tile(u0, (4, 1)))
    dt = tw_py.control_period_s
    p = py.preview_steps
    for k in range(n):
        r = reference.preview(k * dt, p, dt)
        u_py = py.step(y_py, r)
        u_c = cs.step(y_c, r)
        assert cs.status == 0
        b2, d_V = cs.bias()
        d_py = np.asarray(py.last_info.extra.get("input_disturbance_V", [0.0, 0.0]))
        yield u_py, u_c, (py.output_bias, d_py), (b2, d_V), py.last_info.cost, cs
        y_py, y_c = tw_py.step(u_py), tw_c.step(u_c)


@needs_cc
@MAIN_VARIANTS
def test_adaptive_c_step_equals_python_over_10000_closed_loop_periods(model, name, config):
    """The default (Gauss-Newton), the paper's gradient descent and the default over two delays,
    10,000 periods each."""
    worst_u = worst_b = worst_cost = 0.0
    n = 0
    for u_py, u_c, (b_py, d_py), (b_c, d_c), cost_py, cs in closed_loops(model, name,
                                                                      10_000, config):
        worst_u = max(worst_u, float(np.max(np.abs(u_py - u_c))))
        worst_b = max(worst_b, float(np.max(np.abs(b_py - b_c))),
                      float(np.max(np.abs(d_py - d_c))))
        cost_c = cs.last_cost()
        worst_cost = max(worst_cost, abs(cost_py - cost_c) / max(abs(cost_py), 1e-12))
        n += 1
    assert n == 10_000
    assert worst_u <= 1e-9, f"commands differ by up to {worst_u:.3e} V"
    assert worst_b <= 1e-9, f"adaptation states differ by up to {worst_b:.3e}"
    assert worst_cost <= 1e-6, f"costs differ by up to {worst_cost:.3e} (relative)"


@needs_cc
@MAIN_VARIANTS
def test_c_step_equals_python_beyond_the_box_and_at_the_limits(model, name, config):
    """The first-order extension, the anti-windup and the feasible plans, in C as in Python."""
    worst_u = worst_b = 0.0
    at_limit = 0
    for u_py, u_c, (b_py, d_py), (b_c, d_c), _, _cs in closed_loops(
            model, name, 1500, config, reference=BEYOND_THE_BOX):
        worst_u = max(worst_u, float(np.max(np.abs(u_py - u_c))))
        worst_b = max(worst_b, float(np.max(np.abs(b_py - b_c))),
                      float(np.max(np.abs(d_py - d_c))))
        at_limit += int(np.any(u_py >= np.array([7.0, 4.0]) - 1e-9))
    assert at_limit > 100  # the unreachable level did saturate the commands
    assert worst_u <= 1e-9, f"commands differ by up to {worst_u:.3e} V"
    assert worst_b <= 1e-9, f"adaptation states differ by up to {worst_b:.3e}"


@needs_cc
@pytest.mark.parametrize(("name", "config"), [
    ("adaptive-paper", None),
    ("nnmpc", {"delay_steps": 1, "warm_start": True}),
    ("nnmpc-gn", None),
    ("adaptive", {"disturbance_model": "output", "delay_steps": 1, "tolerance": 0.0}),
    ("adaptive", {"prediction_horizon_steps": 5, "control_horizon_steps": 3}),
    ("adaptive-gd", {"disturbance_model": "output", "tolerance": 1e-4, "iterations": 30,
                     "prediction_horizon_steps": 5, "control_horizon_steps": 3}),
    # over two delays: the late scenario's fixed inputs u(k-1), u_fix (delay 1); the output
    # bias; another weight and horizons
    ("adaptive", {**LATE, "delay_steps": 1}),
    ("nnmpc-gn", {"late_weight": 2.0}),
    ("adaptive", {**LATE, "disturbance_model": "output", "late_weight": 1.0,
                  "prediction_horizon_steps": 5, "control_horizon_steps": 3}),
])
def test_other_exported_variants_equal_python(model, name, config):
    worst = 0.0
    for u_py, u_c, (b_py, _), (b_c, _), _, _ in closed_loops(model, name, 600, config):
        worst = max(worst, float(np.max(np.abs(u_py - u_c))), float(np.max(np.abs(b_py - b_c))))
    assert worst <= 1e-9


@needs_cc
def test_bad_measurement_is_refused_and_leaves_the_state(model):
    py = make_controller("adaptive", model=model)
    cs = CompiledStep(py)
    r = np.full((7, 2), 12.0)
    u1 = cs.step(np.array([12.0, 12.0]), r)
    u_bad = cs.step(np.array([np.nan, 12.0]), r)
    assert cs.status == 2  # FLEXMPC_BAD_INPUT
    np.testing.assert_array_equal(u_bad, u1)
    u2_c = cs.step(np.array([12.1, 11.9]), r)
    py.step(np.array([12.0, 12.0]), r)
    u2_py = py.step(np.array([12.1, 11.9]), r)
    np.testing.assert_allclose(u2_c, u2_py, rtol=0, atol=1e-9)


@needs_cc
@MAIN_VARIANTS
def test_exported_files_build_warning_free_and_use_no_heap(model, tmp_path, name, config):
    ctrl = make_controller(name, model=model, config=config)
    paths = write_c(ctrl, tmp_path / "out", model_name="m.npz")
    assert sorted(p.name for p in paths) == ["README.md", "flexmpc_step.c", "flexmpc_step.h"]
    src = (tmp_path / "out" / "flexmpc_step.c").read_text()
    hdr = (tmp_path / "out" / "flexmpc_step.h").read_text()
    assert set(re.findall(r"#include\s+[<\"]([^>\"]+)", src + hdr)) == {"math.h",
                                                                        "flexmpc_step.h"}
    assert not re.search(r"\b(malloc|calloc|realloc|free|printf)\s*\(", src)
    for api in ("flexmpc_init", "flexmpc_reset", "flexmpc_step", "flexmpc_bias"):
        assert re.search(rf"\b{api}\s*\(", hdr), api
    obj = tmp_path / "step.o"
    proc = subprocess.run([find_compiler(), "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic",
                           "-Werror", "-c", str(tmp_path / "out" / "flexmpc_step.c"), "-o",
                           str(obj)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    # the model's first weight is in the source, exactly
    assert repr(float(ctrl.weights.w1[0, 0])) in src


@pytest.mark.parametrize("name", ["robust", "adaptive-terminal", "full-update"])
def test_unsupported_variants_are_refused(model, name):
    ctrl = make_controller(name, model=model)
    with pytest.raises(InputError, match="C export covers"):
        check_exportable(ctrl)
    with pytest.raises(InputError):
        generate_c(ctrl)


def test_export_c_command(model, tmp_path):
    path = tmp_path / "m.npz"
    model.save(path)
    out = tmp_path / "c"
    assert main(["export-c", "--model", str(path), "--out", str(out)]) == 0
    readme = (out / "README.md").read_text()
    assert "flexmpc_step" in readme and "P = 7" in readme and "M = 2" in readme
    assert main(["export-c", "--model", str(path), "--out", str(out), "--controller",
                 "robust"]) == 2
    assert main(["export-c", "--model", str(tmp_path / "none.npz"), "--out", str(out)]) == 2
    (tmp_path / "file").write_text("x")
    assert main(["export-c", "--model", str(path), "--out", str(tmp_path / "file")]) == 2


@needs_cc
@pytest.mark.parametrize(("name", "config"), [
    ("adaptive", {}),
    ("adaptive-gd", {}),
    ("nnmpc-gn", {}),
    ("adaptive", {"prediction_horizon_steps": 5, "control_horizon_steps": 3}),
    ("adaptive", PLAIN),
])
def test_readme_states_the_size_of_the_state(model, name, config):
    from flexmpc.codegen.c_step import state_bytes

    ctrl = make_controller(name, model=model, config=config)
    cs = CompiledStep(ctrl)
    size = int(cs._lib.flexmpc_state_size())
    assert size == state_bytes(ctrl.snapshot())
    assert f"about {size} bytes" in generate_c(ctrl).readme


def test_late_scenario_is_rendered_only_with_its_weight(model):
    """late_weight = 0 renders the C of a config without it, byte for byte; late_weight > 0 adds
    the late scenario (and states it); no template condition line is left in any file."""
    plain = generate_c(make_controller("nnmpc-gn", model=model))
    zero = generate_c(make_controller("nnmpc-gn", model=model, config={"late_weight": 0.0}))
    late = generate_c(make_controller("adaptive", model=model))
    assert late == generate_c(make_controller("adaptive", model=model, config=LATE))
    assert zero == plain
    assert "late_cost" not in plain.source and "LATE_WEIGHT" not in plain.source
    assert "static const double LATE_WEIGHT = 0.5;" in late.source
    assert "late_cost(s, (const double (*)[2])s->trial)" in late.source
    assert "late-scenario weight 0.5" in late.header and "0.5 times its tracking" in late.readme
    for src in (plain, late):
        for text in (src.header, src.source, src.readme):
            assert not re.search(r"^@", text, flags=re.M)


def test_template_conditions_resolve_and_refuse_malformed_blocks():
    from flexmpc.codegen.c_step import _select

    text = "a\n@if X\nb\n@if Y\nc\n@else\nd\n@endif\n@else\ne\n@endif\nf\n"
    assert _select(text, {"X": True, "Y": False}) == "a\nb\nd\nf\n"
    assert _select(text, {"X": True, "Y": True}) == "a\nb\nc\nf\n"
    assert _select(text, {"X": False, "Y": True}) == "a\ne\nf\n"
    for bad in ("@if Z\nx\n@endif\n", "@if X\nx\n", "x\n@endif\n", "@else\n", "@iff X\n"):
        with pytest.raises(RuntimeError):
            _select(bad, {"X": True})


# ------------------------------------------------------------------- the true force behind the sensor
#: The true-force terms on (the load cell's filter as the calibrated twin's), over two delays
#: (``adaptive``'s default) and on the plain cost, with the tracking rows, the bound, or both.
TRUE_FORCE_VARIANTS = pytest.mark.parametrize("config", [
    {"sensor_filter_s": 0.02, "true_force_weight": 0.3, "overshoot_weight": 30.0},
    {**PLAIN, "sensor_filter_s": 0.02, "true_force_weight": 0.0, "overshoot_weight": 100.0},
    {**PLAIN, "sensor_filter_s": 0.05, "true_force_weight": 1.0, "overshoot_weight": 0.0,
     "delay_steps": 1},
], ids=["late-both", "plain-bound", "plain-tracking-delay1"])

_COMPILED: dict[str, tuple] = {}


def _compiled(model, config):
    key = repr(sorted(config.items()))
    if key not in _COMPILED:
        py = make_controller("adaptive", model=model, config=config)
        _COMPILED[key] = (py, CompiledStep(py))
    return _COMPILED[key]


@needs_cc
@TRUE_FORCE_VARIANTS
def test_true_force_c_step_equals_python_in_closed_loop_on_a_filtered_twin(model, config):
    import dataclasses

    from flexmpc.plant import PlantParams
    params = dataclasses.replace(PlantParams(), loadcell_filter_time_constant_s=0.02)
    tw_py, tw_c = FlexurePrinterTwin(params, seed=3), FlexurePrinterTwin(params, seed=3)
    py = make_controller("adaptive", model=model, config=config,
                         input_limits_V=tw_py.input_limits_V)
    assert py.problem.true_force_on
    cs = CompiledStep(py)
    y_py, y_c = tw_py.reset(seed=3), tw_c.reset(seed=3)
    u0 = tw_py.initial_command_V
    py.reset(np.tile(y_py, (4, 1)), np.tile(u0, (4, 1)))
    cs.reset(np.tile(y_c, (4, 1)), np.tile(u0, (4, 1)))
    dt, p = tw_py.control_period_s, py.preview_steps
    ref = StepReference(levels_N=(12.0, 14.0, 11.0, 13.5, 12.0) * 2, hold_s=0.5)
    worst = 0.0
    for k in range(1000):
        r = ref.preview(k * dt, p, dt)
        u_py, u_c = py.step(y_py, r), cs.step(y_c, r)
        assert cs.status == 0
        worst = max(worst, float(np.max(np.abs(u_py - u_c))))
        assert cs.last_cost() == pytest.approx(py.last_info.cost, rel=1e-6, abs=1e-12)
        y_py, y_c = tw_py.step(u_py), tw_c.step(u_c)
    assert worst <= 1e-9, f"commands differ by up to {worst:.3e} V"


@needs_cc
@TRUE_FORCE_VARIANTS
@settings(max_examples=examples(10), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1))
def test_true_force_c_step_equals_python_on_random_problems(model, config, seed):
    """Random measurements and previews (steps up and down, within and beyond the bound's
    band), 30 periods from a random start: C and Python agree to 1e-9 on every command and on
    the adaptation's state."""
    rng = np.random.default_rng(seed)
    py, cs = _compiled(model, config)
    y0 = rng.uniform(10.0, 14.0, 2)
    u0 = rng.uniform([4.0, 0.6], [5.5, 1.4])
    py.reset(np.tile(y0, (4, 1)), np.tile(u0, (4, 1)))
    cs.reset(np.tile(y0, (4, 1)), np.tile(u0, (4, 1)))
    y = y0.copy()
    for _ in range(30):
        r = np.repeat(rng.uniform(10.0, 14.5, (1, 2)), py.preview_steps, axis=0)
        r[: rng.integers(0, py.preview_steps)] = y  # the step arrives within the preview
        u_py, u_c = py.step(y, r), cs.step(y, r)
        np.testing.assert_allclose(u_c, u_py, rtol=0, atol=1e-9)
        b2, _ = cs.bias()
        np.testing.assert_allclose(b2, py.output_bias, rtol=0, atol=1e-9)
        y = y + rng.normal(0.0, 0.3, 2)
