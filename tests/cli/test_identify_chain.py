"""``flexmpc identify`` prints the chain it records: loop delay, dominant lag, and the sensor's
filter from a stated source (``--sensor-filter-s``, the twin's own, else unknown)."""

from __future__ import annotations

import pytest

from flexmpc.cli import main
from flexmpc.ident.model_io import read_narx

QUICK = ["--samples", "2500", "--restarts", "1", "--max-iter", "5", "--no-progress"]


def test_a_twin_run_records_the_twins_filter_and_prints_the_chain(tmp_path, capsys):
    out, rec = tmp_path / "m.npz", tmp_path / "rec.csv"
    assert main(["identify", "--plant", "calibrated", "--out", str(out), "--save-data",
                 str(rec), *QUICK]) == 0
    line = [s for s in capsys.readouterr().out.splitlines() if s.startswith("chain: ")]
    assert line and line[0].startswith("chain: loop delay 2 period(s); dominant lag inner ")
    assert line[0].endswith("sensor filter 20.0 ms (the twin's load-cell filter)")
    meta = read_narx(out).metadata
    assert meta["sensor_filter_source"] == "twin" and meta["sensor_filter_s"] == 0.02
    assert all(0.016 <= v <= 0.024 for v in meta["dominant_lag_s"])

    # the same record from a file: the data do not say how much of the lag is the sensor's
    out2 = tmp_path / "m2.npz"
    assert main(["identify", "--data", str(rec), "--out", str(out2), *QUICK[2:]]) == 0
    assert "sensor filter unknown (not stated)" in capsys.readouterr().out
    meta2 = read_narx(out2).metadata
    assert (meta2["sensor_filter_s"], meta2["sensor_filter_source"]) == (None, "unknown")
    assert meta2["dominant_lag_s"] == pytest.approx(meta["dominant_lag_s"], rel=1e-9)

    out3 = tmp_path / "m3.npz"
    assert main(["identify", "--data", str(rec), "--out", str(out3), "--sensor-filter-s",
                 "0.02", *QUICK[2:]]) == 0
    assert "sensor filter 20.0 ms (as stated)" in capsys.readouterr().out
    assert read_narx(out3).metadata["sensor_filter_source"] == "option"


@pytest.mark.parametrize("value", ["-0.01", "1.5", "nan", "inf", "abc"])
def test_a_bad_sensor_filter_exits_2_naming_the_option(tmp_path, capsys, value):
    out = tmp_path / "m.npz"
    assert main(["identify", "--out", str(out), "--sensor-filter-s", value, *QUICK]) == 2
    assert "--sensor-filter-s" in capsys.readouterr().err
    assert not out.exists()
