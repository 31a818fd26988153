"""Datasets: collection from a plant, file round trips, refusal of bad logs, the split."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from flexmpc.errors import InputError
from flexmpc.ident import COLUMNS, IdentData, collect, read_dataset, write_dataset
from flexmpc.ident.excitation import pulse_train
from flexmpc.plant import FlexurePrinterTwin


def test_collect_records_the_plant_answer_to_the_previous_command():
    u = pulse_train(50, seed=1)
    data = collect(FlexurePrinterTwin(seed=2), u, seed=2)
    twin = FlexurePrinterTwin(seed=2)
    y0 = twin.reset(seed=2, u0_V=u[0])
    np.testing.assert_array_equal(data.y[0], y0)
    np.testing.assert_array_equal(data.y[1], twin.step(u[0]))
    np.testing.assert_allclose(np.diff(data.time_s), 0.01)
    assert data.source["plant_params"]["loadcell_noise_N"] == 0.015


def test_collect_refuses_commands_outside_the_limits():
    u = np.full((10, 2), 1.0)
    u[3, 0] = 99.0
    with pytest.raises(InputError, match=r"u\[3, 0\] = 99.0 V is outside"):
        collect(FlexurePrinterTwin(), u)


def test_pulse_train_has_the_paper_ranges_and_pulse_length(twin_record):
    u = twin_record.u
    assert 4.0 <= u[:, 0].min() and u[:, 0].max() <= 5.5
    assert 0.5 <= u[:, 1].min() and u[:, 1].max() <= 1.5
    changes = np.flatnonzero(np.any(np.diff(u, axis=0) != 0, axis=1)) + 1
    assert set(np.diff(changes)) == {100}  # 1 s pulses at 10 ms


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_file_round_trip_is_exact(tmp_path, twin_record, suffix):
    path = write_dataset(twin_record, tmp_path / f"d{suffix}")
    back = read_dataset(path)
    np.testing.assert_array_equal(back.u, twin_record.u)
    np.testing.assert_array_equal(back.y, twin_record.y)
    assert back.sha256() == twin_record.sha256()
    assert list(pd.read_csv(path).columns if suffix == ".csv" else pd.read_parquet(path).columns) \
        == list(COLUMNS)


def _frame(n=300):
    t = np.arange(n) * 0.01
    return pd.DataFrame(
        {"time_s": t, "u_inner_V": 4.5, "u_outer_V": 1.0, "force_inner_N": 12.0,
         "force_outer_N": 12.0}
    )


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda f: f.drop(columns="force_outer_N"), "column 'force_outer_N' is missing"),
        (lambda f: f.assign(u_outer_V=np.where(f.index == 17, np.nan, 1.0)),
         "row 17, column 'u_outer_V'"),
        (lambda f: f.assign(force_inner_N=["x" if i == 5 else 1.0 for i in f.index]),
         "row 5, column 'force_inner_N'"),
        (lambda f: f.assign(time_s=np.where(f.index == 40, 0.0, f.time_s)),
         "row 40, column 'time_s'.*does not increase"),
        (lambda f: f.assign(time_s=f.time_s + np.where(f.index >= 60, 0.005, 0.0)),
         "row 60, column 'time_s'.*sample period"),
        (lambda f: f.iloc[:50], "50 rows, too few samples"),
    ],
)
def test_bad_logs_are_refused_with_row_and_column(tmp_path, edit, message):
    path = tmp_path / "log.csv"
    edit(_frame()).to_csv(path, index=False)
    with pytest.raises(InputError, match=message):
        read_dataset(path)


def test_wrong_period_against_the_plant_is_refused(tmp_path):
    path = tmp_path / "log.parquet"
    _frame().to_parquet(path, index=False)
    with pytest.raises(InputError, match="row 1, column 'time_s'"):
        read_dataset(path, period_s=0.02)
    assert read_dataset(path, period_s=0.01).n_samples == 300


def test_unreadable_and_misnamed_files_are_refused(tmp_path):
    bad = tmp_path / "log.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(InputError, match="unreadable"):
        read_dataset(bad)
    with pytest.raises(InputError, match=r"\.parquet or \.csv"):
        read_dataset(tmp_path / "log.txt")
    with pytest.raises(InputError, match="does not exist"):
        read_dataset(tmp_path / "none.csv")


def test_split_is_chronological(twin_record):
    train, test = twin_record.split(0.2)
    assert train.n_samples == 3200 and test.n_samples == 800
    assert train.time_s[-1] < test.time_s[0]
    np.testing.assert_array_equal(np.concatenate([train.y, test.y]), twin_record.y)
    with pytest.raises(InputError, match="test_fraction"):
        twin_record.split(0.0)


def test_identdata_refuses_inconsistent_arrays():
    with pytest.raises(InputError, match="rows"):
        IdentData(np.arange(3.0), np.ones((4, 2)), np.ones((4, 2)), 0.01, {})
