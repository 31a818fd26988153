"""``check_model`` over the NARX models, and that it catches broken ones."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from flexmpc.checks import check_model
from flexmpc.ident import NarxNet


def test_fitted_narx_passes(small_net):
    check_model(small_net)


def test_loaded_narx_passes(small_net, tmp_path):
    small_net.save(tmp_path / "m.npz")
    check_model(NarxNet.load(tmp_path / "m.npz"), check_io=False)


def test_multi_lag_narx_passes(twin_record):
    from flexmpc.ident import NarxConfig

    net = NarxNet(NarxConfig(n_y=3, n_u=1, hidden=4, max_iter=5, restarts=1))
    check_model(net.fit(twin_record.u[:1000], twin_record.y[:1000]))


class _WrongJacobian:
    """Delegates to a NarxNet but returns a wrong input Jacobian."""

    def __init__(self, net):
        self._net = net

    def __getattr__(self, name):
        return getattr(self._net, name)

    def jacobian_inputs(self, x):
        return self._net.jacobian_inputs(x) * 1.01


def test_a_wrong_input_jacobian_is_caught(small_net):
    with pytest.raises(AssertionError, match="jacobian_inputs"):
        check_model(_WrongJacobian(small_net), check_io=False)


def test_a_wrong_feature_order_is_caught(small_net):
    broken = copy.deepcopy(small_net)
    original = broken.features

    def swapped(u, y):
        x = original(u, y)
        return np.concatenate([x[:, 2:4], x[:, 0:2], x[:, 4:]], axis=1)

    broken.features = swapped
    with pytest.raises(AssertionError, match="eq. \\(2\\)"):
        check_model(broken, check_io=False)
