"""``simulate_closed_loop``: the previews a controller is given, and its diagnostics record."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.control.protocol import ControllerInfo
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.sim import (
    ConstantReference,
    ProfileReference,
    RampReference,
    SineReference,
    StepReference,
    simulate_closed_loop,
)
from flexmpc.sim.references import Reference


class Recorder:
    """Holds a command and keeps a copy of every preview it is given."""

    def __init__(self, preview_steps: int) -> None:
        self.preview_steps = preview_steps
        self.previews: list[np.ndarray] = []
        self.last_info = ControllerInfo()

    def reset(self, y_past, u_past) -> None:
        self.previews.clear()

    def step(self, y_measured, reference_future):
        self.previews.append(np.array(reference_future, copy=True))
        return np.array([4.75, 1.0])


class Shifted(Reference):
    """A user's reference with its own preview (not elementwise in time)."""

    duration_s = 5.0

    def values_N(self, t_s):
        t = np.asarray(t_s, dtype=float)
        return np.column_stack([12.0 + 0.1 * t, 12.0 - 0.1 * t])

    def preview(self, t_s, steps, period_s):
        return self.values_N(t_s + period_s * np.arange(1, steps + 1)) + 0.5


REFS = [StepReference(), RampReference(), SineReference(frequency_Hz=1.37),
        ConstantReference(level_N=(11.0, 13.0)),
        ProfileReference(np.array([0.0, 1.0, 2.5]),
                         np.array([[12.0, 12.0], [11.0, 13.0], [14.0, 10.0]])),
        Shifted()]


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
def test_every_period_gets_exactly_the_references_preview(ref):
    """Over more than one block of batched previews, each equals ``reference.preview``."""
    twin = FlexurePrinterTwin(seed=0)
    ctrl = Recorder(7)
    res = simulate_closed_loop(twin, ctrl, ref, 25.0, seed=0)
    dt = twin.control_period_s
    assert len(ctrl.previews) == res.time_s.size == 2500
    for k, got in enumerate(ctrl.previews):
        np.testing.assert_array_equal(got, ref.preview(res.time_s[k], 7, dt))


def test_a_zero_solve_time_is_filled_in_by_the_loop():
    res = simulate_closed_loop(FlexurePrinterTwin(seed=0), Recorder(1), ConstantReference(),
                               0.1, seed=0)
    assert np.all(res.solve_time_s > 0)
