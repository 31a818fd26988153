"""The paired verdict rule (flexmpc.sim.paired): symmetric, never better both ways, finds an
offset beyond the noise, and calls pure noise better only at its stated rate."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.errors import InputError
from flexmpc.sim.paired import NOISE_BETTER_RATE, VERDICTS, paired_verdict
from tests.conftest import examples

OTHER_WAY = {"better": "worse", "worse": "better", "not distinguishable": "not distinguishable"}

values = st.floats(-1e3, 1e3, allow_nan=False)
paired = st.integers(1, 12).flatmap(
    lambda n: st.tuples(st.lists(values, min_size=n, max_size=n),
                        st.lists(values, min_size=n, max_size=n)))


@settings(max_examples=examples(200), deadline=None)
@given(paired, st.booleans())
def test_the_rule_is_symmetric_and_never_better_both_ways(ab, lower):
    a, b = ab
    ab_v = paired_verdict(a, b, lower_is_better=lower)
    ba_v = paired_verdict(b, a, lower_is_better=lower)
    assert ab_v["verdict"] in VERDICTS
    assert ba_v["verdict"] == OTHER_WAY[ab_v["verdict"]]
    assert not (ab_v["verdict"] == "better" and ba_v["verdict"] == "better")
    # lower-is-better on a is higher-is-better on -a
    neg = paired_verdict([-v for v in a], [-v for v in b], lower_is_better=not lower)
    assert neg["verdict"] == ab_v["verdict"]


@settings(max_examples=examples(100), deadline=None)
@given(st.integers(2, 10), st.floats(0.001, 1.0), st.floats(2.5, 100.0),
       st.integers(0, 2**31 - 1), st.floats(0.01, 10.0))
def test_a_constant_offset_beyond_the_noise_is_found(n, noise, ratio, seed, level):
    # B's metric is A's plus an offset of `ratio` times the largest paired noise: every seed
    # shows it and its mean exceeds twice the spread (a spread below the range of the noise)
    rng = np.random.default_rng(seed)
    a = level + rng.uniform(0.0, 1.0, n)
    jitter = rng.uniform(-noise, noise, n)
    b = a + ratio * noise + jitter
    v = paired_verdict(a, b)
    assert v["verdict"] == "better" and v["wins"] == n
    assert paired_verdict(b, a)["verdict"] == "worse"
    assert v["mean_difference"] == pytest.approx(np.mean(b - a))


@settings(max_examples=examples(5), deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(sorted(NOISE_BETTER_RATE)))
def test_pure_noise_is_better_at_no_more_than_the_stated_rate(seed, n):
    # 4000 comparisons of two controllers alike but for independent noise on each seed: the
    # share called "better" stays within its stated rate (binomial: 5 standard deviations)
    rng = np.random.default_rng(seed)
    trials = 4000
    a = 0.05 + 0.002 * rng.standard_normal((trials, n))
    b = 0.05 + 0.002 * rng.standard_normal((trials, n))
    better = sum(paired_verdict(a[i], b[i])["verdict"] == "better" for i in range(trials))
    rate = NOISE_BETTER_RATE[n]
    assert better / trials <= rate + 5 * np.sqrt(rate * (1 - rate) / trials)
    # and it is no rule that never says better: the rate is not far below the stated one
    assert better / trials >= rate - 5 * np.sqrt(rate * (1 - rate) / trials)


def test_four_of_five_seeds_and_two_spreads_are_both_needed():
    a = np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    # better by 0.1 in 4 seeds (4 of 5 wins), worse by 0.01 in one: mean 0.078 N, standard
    # deviation 0.049 N -- the mean is not two of them
    assert paired_verdict(a, a + [0.1, 0.1, 0.1, 0.1, -0.01])["verdict"] == "not distinguishable"
    # better by 0.1 in 4 seeds and 0.09 in the fifth: mean 0.098, standard deviation 0.0045
    tight = paired_verdict(a, a + [0.1, 0.1, 0.1, 0.1, 0.09])
    assert tight["verdict"] == "better" and tight["wins"] == 5
    # 3 of 5 seeds better, however large the mean: not enough seeds
    few = paired_verdict(a, a + [1.0, 1.0, 1.0, 0.0, 0.0])
    assert few["wins"] == 3 and few["verdict"] == "not distinguishable"
    # the same difference on every seed: no spread, better in all
    assert paired_verdict(a, a + 0.01)["verdict"] == "better"
    # equal everywhere, or one seed: not distinguishable
    assert paired_verdict(a, a)["verdict"] == "not distinguishable"
    one = paired_verdict([1.0], [2.0])
    assert one["verdict"] == "not distinguishable" and one["std_difference"] is None


@pytest.mark.parametrize("kw, name", [
    ({"a": [], "b": []}, "a"),
    ({"a": [1.0, float("nan")], "b": [1.0, 2.0]}, "a"),
    ({"a": [1.0, 2.0], "b": [[1.0], [2.0]]}, "b"),
    ({"a": [1.0, 2.0], "b": [1.0]}, "a and b"),
    ({"a": ["x"], "b": [1.0]}, "a"),
    ({"a": [1.0], "b": [1.0], "spreads": 0.0}, "spreads"),
    ({"a": [1.0], "b": [1.0], "min_win_share": 1.5}, "min_win_share"),
])
def test_bad_input_names_the_argument(kw, name):
    with pytest.raises(InputError, match=name):
        paired_verdict(**kw)
