"""The built-in references by kind: one name per class, a spec (plain data) that turns back into
the same reference, and clear refusals of bad specs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.errors import InputError
from flexmpc.sim.references import (
    REFERENCE_KINDS,
    REFERENCE_NAMES,
    ConstantReference,
    ProfileReference,
    RampReference,
    SineReference,
    StepReference,
    make_reference,
    reference_from_spec,
)
from tests.conftest import examples

_F = st.floats(1.0, 30.0)
_REFS = st.one_of(
    st.builds(StepReference, levels_N=st.lists(_F, min_size=1, max_size=5).map(tuple),
              hold_s=st.floats(0.1, 5.0)),
    st.builds(StepReference, levels_N=st.lists(st.tuples(_F, _F), min_size=1, max_size=4)
              .map(tuple), hold_s=st.floats(0.1, 5.0)),
    st.builds(RampReference, low_N=_F, high_N=_F, hold_s=st.floats(0.1, 3.0),
              ramp_s=st.floats(0.1, 3.0)),
    st.builds(SineReference, mean_N=st.floats(5.0, 20.0), amplitude_N=st.floats(0.0, 3.0),
              frequency_Hz=st.floats(0.01, 5.0), duration_s=st.floats(0.5, 30.0)),
    st.builds(ConstantReference, level_N=st.one_of(_F, st.tuples(_F, _F)),
              duration_s=st.floats(0.5, 30.0)),
)


@settings(max_examples=examples(80), deadline=None)
@given(ref=_REFS)
def test_a_spec_is_plain_data_and_turns_back_into_the_same_reference(ref):
    spec = ref.to_spec()
    assert spec["kind"] == ref.kind and REFERENCE_KINDS[ref.kind] is type(ref)
    back = reference_from_spec(json.loads(json.dumps(spec)))  # through JSON, as a task's
    assert back == ref
    t = np.linspace(0.0, ref.duration_s, 57)
    np.testing.assert_array_equal(back.values_N(t), ref.values_N(t))


def test_every_named_reference_is_its_kind():
    assert REFERENCE_NAMES == ("step", "ramp", "sine", "constant")
    for name in REFERENCE_NAMES:
        assert make_reference(name).kind == name


def test_bad_specs_are_refused():
    with pytest.raises(InputError, match="reference kind must be one of step, ramp, sine, "
                                         "constant, got 'square'"):
        reference_from_spec({"kind": "square"})
    with pytest.raises(InputError, match="reference 'sine' has no parameter 'phase'"):
        reference_from_spec({"kind": "sine", "phase": 1.0})
    with pytest.raises(InputError, match="ProfileReference has no spec"):
        ProfileReference(np.array([0.0, 1.0]), np.full((2, 2), 12.0)).to_spec()
