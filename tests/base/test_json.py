"""The one JSON sanitiser: every numpy value becomes JSON, NaN becomes null, nothing else changes."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from flexmpc._json import jsonable


@given(hnp.arrays(np.float64, hnp.array_shapes(max_dims=3, max_side=4)))
def test_float_arrays_become_nested_lists_with_none_for_non_finite(a):
    out = jsonable({"a": a})
    json.dumps(out, allow_nan=False)
    back = np.array(out["a"], dtype=float)  # None -> nan
    assert back.shape == a.shape
    finite = np.isfinite(a)
    np.testing.assert_array_equal(back[finite], a[finite])
    assert np.all(np.isnan(back[~finite]))


def test_numpy_scalars_tuples_and_keys():
    out = jsonable({1: (np.int32(3), np.float32(0.5), np.bool_(False)), "s": "x", "n": None,
                    "inf": float("inf")})
    assert out == {"1": [3, 0.5, False], "s": "x", "n": None, "inf": None}
    assert type(out["1"][0]) is int and type(out["1"][2]) is bool
    json.dumps(out, allow_nan=False)


@given(st.recursive(st.none() | st.booleans() | st.integers() | st.text(max_size=5)
                    | st.floats(allow_nan=False, allow_infinity=False),
                    lambda kids: st.lists(kids, max_size=3)
                    | st.dictionaries(st.text(max_size=3), kids, max_size=3), max_leaves=10))
def test_plain_json_is_left_as_it_is(value):
    assert jsonable(value) == value
