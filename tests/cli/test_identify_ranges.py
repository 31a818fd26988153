"""``flexmpc identify --inner-range-V/--outer-range-V``: a wider excitation box, refused if bad."""

from __future__ import annotations

import numpy as np

from flexmpc.cli import main
from flexmpc.ident import NarxNet


def test_wider_excitation_box_sets_the_model_scaling(tmp_path):
    out = tmp_path / "wide.npz"
    rc = main(
        ["identify", "--samples", "1500", "--restarts", "1", "--max-iter", "20", "--out", str(out),
         "--inner-range-V", "3.5", "6.2", "--outer-range-V", "0.0", "2.2", "--no-progress"]
    )
    assert rc == 0
    model = NarxNet.load(out)
    u_min, u_max = model.scaler_.u_min_, model.scaler_.u_max_
    assert np.all(u_min < np.array([4.0, 0.5])) and np.all(u_max > np.array([5.5, 1.5]))
    assert np.all(u_min >= np.array([3.5, 0.0]) - 1e-12)
    assert np.all(u_max <= np.array([6.2, 2.2]) + 1e-12)


def test_bad_ranges_exit_2_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert main(["identify", "--samples", "500", "--out", str(out), "--inner-range-V", "5", "4"]) == 2
    assert "--inner-range-V" in capsys.readouterr().err
    assert main(["identify", "--samples", "500", "--out", str(out), "--outer-range-V", "-9", "1"]) == 2
    assert not out.exists()
