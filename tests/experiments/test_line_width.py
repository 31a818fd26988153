"""The width a contact force prints (Table V's fit) and the line-width deviation of a run."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.experiments.closed_loop import closed_loop
from flexmpc.experiments.line_width import (
    FORCE_N,
    line_width_curve,
    line_width_model,
    nominal_pressure_MPa,
)


def test_the_curve_prints_the_stamps_width_at_the_papers_force_and_more_under_more_force():
    force, width = line_width_curve()
    model = line_width_model()
    assert width[list(force).index(FORCE_N)] == pytest.approx(model["w0_um"], abs=1e-9)
    assert np.all(np.diff(force) > 0) and np.all(np.diff(width) > 0)
    # the Hertz-like contact widens with force, so the pressure (and the width) grows ever
    # more slowly: a concave curve
    assert np.all(np.diff(width, 2) < 0)
    # about 0.1 um per N at 15 N: S times the pressure's slope in force there
    dp_dF = (nominal_pressure_MPa(16.0)["p0_MPa"] - nominal_pressure_MPa(14.0)["p0_MPa"]) / 2.0
    slope = (width[15] - width[13]) / 2.0
    assert slope == pytest.approx(model["sensitivity_um_per_MPa"] * dp_dF, rel=1e-9)
    assert 0.05 < slope < 0.2
    with pytest.raises(ValueError):
        width[0] = 0.0  # one curve per process, shared: read-only


def test_a_runs_width_deviation_follows_its_true_force_error():
    # a PID on a 15 N constant: the width deviation is about the slope at 15 N times the RMSE
    # of the true force (the curve is nearly straight over the force's small excursion)
    ref = {"kind": "constant", "level_N": 15.0, "duration_s": 3.0}
    run = closed_loop("pid", None, ref, seed=3, skip_s=1.0)
    force, width = line_width_curve()
    slope = (width[15] - width[13]) / 2.0
    dev = np.array(run["line_width_deviation_um"])
    rmse_true = np.array(run["rmse_true_force_N"])
    assert np.all(rmse_true > 0)
    np.testing.assert_allclose(dev, slope * rmse_true, rtol=0.05)
