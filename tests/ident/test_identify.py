"""identify_on_plant and the ``flexmpc identify`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexmpc.cli import main
from flexmpc.ident import NarxConfig, NarxNet


def test_identify_on_plant_splits_fits_and_reports(small_ident):
    res = small_ident  # identify_on_plant on 4000 samples (tests/conftest.py)
    assert res.train.n_samples == 3200 and res.test.n_samples == 800
    m = res.metrics
    for key in ("one_step_rmse_N", "multi_step_rmse_N", "free_run_rmse_N"):
        assert len(m[key]["per_output"]) == 2
        assert np.isfinite(m[key]["mean"]) and m[key]["mean"] > 0
    assert m["one_step_rmse_N"]["mean"] < m["free_run_rmse_N"]["mean"]
    assert m["multi_step_rmse_N"]["horizon_steps"] == 7
    assert m["fit_time_s"] > 0 and m["predict_time_s"] > 0
    meta = res.model.metadata_
    assert meta["training_data_sha256"] == res.train.sha256()
    assert meta["plant_params"]["loadcell_noise_N"] == 0.015
    # recompute the one-step metric independently
    pred = res.model.predict(res.test.u, res.test.y)
    rmse = float(np.sqrt(np.mean((pred - res.test.y[2:]) ** 2)))
    assert m["one_step_rmse_N"]["mean"] == pytest.approx(rmse, rel=1e-12)


def test_cli_identify_writes_model_and_metrics(tmp_path, capsys):
    out, js, csv = tmp_path / "m.npz", tmp_path / "id.json", tmp_path / "d.csv"
    code = main([
        "identify", "--samples", "2000", "--seed", "1", "--out", str(out), "--json", str(js),
        "--max-iter", "10", "--restarts", "1", "--no-progress", "--save-data", str(csv),
    ])
    assert code == 0
    metrics = json.loads(js.read_text())
    assert set(metrics["one_step_rmse_N"]) == {"per_output", "mean"}
    assert metrics["n_train"] == 1600
    net = NarxNet.load(out)
    assert net.metadata_["metrics"]["one_step_rmse_N"] == metrics["one_step_rmse_N"]
    assert "one-step test RMSE" in capsys.readouterr().out
    # and the saved record can be fitted again from the file
    out2 = tmp_path / "m2.npz"
    code = main(["identify", "--data", str(csv), "--out", str(out2), "--max-iter", "3",
                 "--restarts", "1", "--no-progress"])
    assert code == 0 and out2.exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--out", "m.txt"], "--out"),
        (["--out", "m.npz", "--samples", "10"], "--samples"),
        (["--out", "m.npz", "--training", "other"], "training"),
        (["--out", "m.npz", "--data", "missing.csv"], "does not exist"),
    ],
)
def test_cli_identify_refuses_bad_usage(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    assert main(["identify", *args, "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "m.npz").exists()


def test_compare_models_rows_share_the_test_split(small_ident):
    from flexmpc.ident.comparison import compare_models

    rows = compare_models(small_ident, names=("arx", "msvr"), kernel_subset=300)
    assert [r["model"] for r in rows] == ["nn", "arx", "msvr"]
    nn = rows[0]
    assert nn["rmse_N"] == pytest.approx(small_ident.metrics["one_step_rmse_N"]["mean"])
    assert nn["fit_time_s"] == small_ident.metrics["fit_time_s"]
    for r in rows:
        assert np.isfinite(r["rmse_N"]) and 0 < r["rmse_N"] < 0.2
        assert r["predict_time_s"] > 0
    assert rows[2]["info"]["subset"] == 300


def test_progress_bar_reaches_the_end_and_callbacks_see_every_iteration(twin_record, capsys):
    from flexmpc.ident import identify_on_data

    calls = []
    res = identify_on_data(
        twin_record, config=NarxConfig(max_iter=4, restarts=2, max_fail=100), progress=True,
        callback=lambda *a: calls.append(a),
    )
    assert [(c[0], c[1], c[2]) for c in calls] == [
        ("one_step", r, i) for r in range(2) for i in range(1, 5)
    ]
    assert "8/8" in capsys.readouterr().err
    assert res.model.fit_info_["restarts"][0]["iterations"] == 4
