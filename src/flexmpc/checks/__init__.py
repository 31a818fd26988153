"""Conformance checkers, in the manner of scikit-learn's ``check_estimator`` and Gymnasium's
``check_env``: each raises ``AssertionError`` naming the first property that fails."""

from flexmpc.checks.controller import check_controller
from flexmpc.checks.model import check_model
from flexmpc.checks.plant import check_plant

__all__ = ["check_plant", "check_controller", "check_model"]
