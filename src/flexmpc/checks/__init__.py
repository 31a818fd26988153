"""Conformance checkers, in the manner of scikit-learn's ``check_estimator`` and Gymnasium's
``check_env``: each raises :class:`ConformanceError` (an ``AssertionError``, raised explicitly, so
that ``python -O`` checks as much) naming the first property that fails."""

from flexmpc.checks._require import ConformanceError
from flexmpc.checks.controller import check_controller
from flexmpc.checks.model import check_model
from flexmpc.checks.plant import check_plant

__all__ = ["ConformanceError", "check_plant", "check_controller", "check_model"]
