"""``flexmpc simulate`` with a model and ``flexmpc compare``: JSON keys, refusals."""

from __future__ import annotations

import json

import pytest

from flexmpc.cli import main


@pytest.fixture(scope="module")
def model_file(model, tmp_path_factory):
    path = tmp_path_factory.mktemp("m") / "m.npz"
    model.save(path)
    return path


def test_simulate_adaptive_writes_the_issue_keys(model_file, tmp_path):
    js = tmp_path / "o.json"
    cfg = tmp_path / "c.toml"
    cfg.write_text("[controller]\niterations = 50\nbias_gain = 0.3\n")
    rc = main(["simulate", "--model", str(model_file), "--controller", "adaptive",
               "--reference", "step", "--config", str(cfg), "--json", str(js)])
    assert rc == 0
    out = json.loads(js.read_text())
    assert out["duration_s"] == pytest.approx(10.0)
    for key in ("rmse_N", "rmse_mean_N", "steady_state_error_N", "overshoot_pct",
                "rise_time_ms", "max_abs_error_N", "solve_time_us", "status_counts",
                "rmse_true_force_N"):
        assert key in out
    assert set(out["solve_time_us"]) == {"median", "p99", "max"}
    assert out["rmse_mean_N"] < 0.3
    assert out["status_counts"] == {"ok": 1000}


def test_simulate_constant_level_and_csv_profile(model_file, tmp_path):
    prof = tmp_path / "p.csv"
    prof.write_text("time_s,ref_inner_N,ref_outer_N\n0,12,12\n1,11,13\n2,11,13\n")
    js = tmp_path / "o.json"
    assert main(["simulate", "--model", str(model_file), "--controller", "nnmpc-gn",
                 "--reference", str(prof), "--json", str(js)]) == 0
    assert json.loads(js.read_text())["duration_s"] == pytest.approx(3.0)
    assert main(["simulate", "--controller", "pid", "--reference", "constant", "--level-N",
                 "11", "--duration-s", "2", "--json", str(js)]) == 0
    assert abs(json.loads(js.read_text())["steady_state_error_N"][0]) < 0.1


def test_bad_config_and_missing_model_exit_2(model_file, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[controller]\nbias_gian = 0.3\n")
    assert main(["simulate", "--model", str(model_file), "--controller", "adaptive",
                 "--config", str(cfg)]) == 2
    assert "bias_gian" in capsys.readouterr().err
    assert main(["simulate", "--controller", "adaptive"]) == 2
    assert "--model" in capsys.readouterr().err
    assert main(["simulate", "--controller", "nosuch", "--model", str(model_file)]) == 2


def test_compare_writes_table4(model_file, tmp_path):
    js = tmp_path / "t.json"
    rc = main(["compare", "--model", str(model_file), "--controllers", "pid,adaptive",
               "--json", str(js)])
    assert rc == 0
    t4 = json.loads(js.read_text())["table4"]
    assert set(t4) == {"pid", "adaptive"}
    for ctrl in t4.values():
        assert set(ctrl) == {"step", "ramp", "sine"}
        for entry in ctrl.values():
            assert len(entry["rmse_N"]) == 2 and entry["rmse_mean_N"] > 0
    assert main(["compare", "--model", str(model_file), "--controllers", "bogus",
                 "--json", str(js)]) == 2
