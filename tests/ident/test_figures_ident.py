"""The Fig. 7-like identification figure."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.errors import InputError
from flexmpc.report.figures_ident import plot_identification


def test_writes_a_png(tmp_path, twin_record, small_net):
    u, y = twin_record.u[3200:], twin_record.y[3200:]
    t = twin_record.time_s[3200:]
    path = plot_identification(t, y, small_net.predict(u, y), tmp_path / "fig7.png", window_s=5)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig7.png"]


def test_refuses_mismatched_shapes(tmp_path):
    t = np.arange(10) * 0.01
    with pytest.raises(InputError, match="prediction_N"):
        plot_identification(t, np.ones((10, 2)), np.ones((10, 2)), tmp_path / "f.png")
    assert not (tmp_path / "f.png").exists()
