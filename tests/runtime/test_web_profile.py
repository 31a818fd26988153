"""Web speed and tension set-point profiles: the twin follows them, the default is unchanged,
bad profiles are refused with the file and the rule named."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.cli import main
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime.web_profile import WebProfile


def test_the_twin_follows_web_set_points_and_reset_restores_them():
    twin = FlexurePrinterTwin(seed=0)
    ref = FlexurePrinterTwin(seed=0)
    twin.reset(seed=0)
    ref.reset(seed=0)
    prof = WebProfile(np.array([0.0, 1.0, 3.0]), np.array([1.0, 10.0, 10.0]),
                      np.array([20.0, 20.0, 25.0]))
    for k in range(400):
        prof.apply(twin, k * 0.01)
        twin.step(np.array([4.75, 1.0]))
    assert twin.web_speed_mm_per_s == pytest.approx(10.0, abs=0.5)
    assert twin.web_tension_N > 22.0
    # the default behaviour is untouched: the same seed, no profile, the same readings as ever
    twin.reset(seed=0)
    a = [twin.step(np.array([4.75, 1.0])) for _ in range(50)]
    b = [ref.step(np.array([4.75, 1.0])) for _ in range(50)]
    assert np.array_equal(np.array(a), np.array(b))


@pytest.mark.parametrize(("speed", "tension"), [(-1.0, 20.0), (200.0, 20.0), (1.0, 0.0),
                                                 (float("nan"), 20.0)])
def test_out_of_range_set_points_are_refused(speed, tension):
    with pytest.raises((ValueError, InputError)):
        FlexurePrinterTwin(seed=0).set_web_setpoints(speed, tension)
    with pytest.raises(InputError):
        WebProfile(np.array([0.0]), np.array([speed]), np.array([tension]))


def test_profile_csv_is_read_and_a_bad_one_refused(tmp_path, capsys):
    good = tmp_path / "web.csv"
    good.write_text("time_s,web_speed_mm_per_s,web_tension_N\n0,0,20\n2,5,20\n4,5,24\n")
    prof = WebProfile.from_csv(good)
    assert prof.at(1.0) == pytest.approx((2.5, 20.0)) and prof.at(10.0) == (5.0, 24.0)
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,web_speed_mm_per_s\n0,1\n")
    assert main(["serve-twin", "--insecure", "--lock-step", "--web-profile", str(bad),
                 "--duration-s", "0.1"]) == 2
    assert "--web-profile" in capsys.readouterr().err
