"""The one range check of settings, and the one source of the machine's command limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexmpc._limits import COMMAND_MAX_V, COMMAND_MIN_V, DEFAULT_INPUT_LIMITS_V, RETRACT_V
from flexmpc._validate import check_bool, check_int, check_number
from flexmpc.control import PIDConfig
from flexmpc.control.nnmpc import NNMPCConfig
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin, PlantParams, PlantParamsError
from flexmpc.runtime.supervisor import SupervisorConfig


@given(st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.booleans())
def test_check_number_accepts_exactly_the_interval(v, low_open, high_open):
    lo, hi = -1.0, 2.0
    inside = (math.isfinite(v) and (v > lo if low_open else v >= lo)
              and (v < hi if high_open else v <= hi))
    if inside:
        assert check_number("x_N", v, lo, hi, low_open=low_open, high_open=high_open) == v
    else:
        with pytest.raises(InputError, match=r"x_N must be a number in [\[(]-1.0, 2.0[\])], got"):
            check_number("x_N", v, lo, hi, low_open=low_open, high_open=high_open)


@given(st.integers(-10, 10))
def test_check_int_accepts_python_and_numpy_integers_in_range(v):
    if 0 <= v <= 5:
        assert check_int("n", v, 0, 5) == v and check_int("n", np.int64(v), 0, 5) == v
    else:
        with pytest.raises(InputError, match=r"n must be an integer in \[0, 5\], got"):
            check_int("n", v, 0, 5)


def test_bools_strings_and_floats_are_refused_where_numbers_or_flags_are_due():
    for bad in (True, "1", None, [1]):
        with pytest.raises(InputError):
            check_number("x", bad)
    with pytest.raises(InputError, match="n must be an integer >= 1, got 2.0"):
        check_int("n", 2.0, 1)
    with pytest.raises(PlantParamsError, match="flag must be true or false, got 1"):
        check_bool("flag", 1, error=PlantParamsError)
    assert check_number("x", 3) == 3.0 and isinstance(check_number("x", 3), float)


def test_every_settings_class_refuses_through_it():
    with pytest.raises(PlantParamsError, match="plant parameter 'web_speed_mm_per_s' must be a "
                                               r"number in \(0.0, 100.0\], got 0.0"):
        PlantParams(web_speed_mm_per_s=0.0)
    with pytest.raises(PlantParamsError, match="'n_strips' must be an integer"):
        PlantParams(n_strips=2.5)
    with pytest.raises(InputError, match="compute_budget_fraction must be a number in"):
        SupervisorConfig(compute_budget_fraction=0.0)


def test_the_command_limits_have_one_source():
    params = PlantParams()
    assert params.command_min_V == COMMAND_MIN_V and params.command_max_V == COMMAND_MAX_V
    np.testing.assert_array_equal(FlexurePrinterTwin(params).input_limits_V, DEFAULT_INPUT_LIMITS_V)
    assert NNMPCConfig().input_limits_V == DEFAULT_INPUT_LIMITS_V
    assert PIDConfig().input_limits_V == DEFAULT_INPUT_LIMITS_V
    assert SupervisorConfig().retract_V == RETRACT_V
    lo, hi = np.array(DEFAULT_INPUT_LIMITS_V).T
    assert np.all(lo <= RETRACT_V) and np.all(np.array(RETRACT_V) <= hi)
