"""Conformance checkers, in the manner of scikit-learn's ``check_estimator`` and Gymnasium's
``check_env``: each raises ``AssertionError`` naming the first property that fails."""

from flexmpc.checks.plant import check_plant

__all__ = ["check_plant"]
