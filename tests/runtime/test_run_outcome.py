"""The run's exit status (0 held, 1 fault, 2 refused, 3 poor tracking, 4 lift-off timeout), the
lift-off's completion rule, and a twin with two periods more delay than designed: each default
controller holds or stops with its cause named within 2 s of the start of its oscillation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexmpc.cli import main
from flexmpc.runtime.outcome import run_outcome
from flexmpc.runtime.runlog import read_run_log


def _summary(**kw):
    s = {"stop_cause": "run finished", "aborted": False, "transitions": [],
         "rmse_engaged_N": [0.03, 0.04], "warnings": [], "loop_delay_periods": {"mismatch": ""}}
    s.update(kw)
    return s


@pytest.mark.parametrize(("kw", "status"), [
    ({}, 0),
    ({"aborted": True, "stop_cause": "connection lost"}, 1),
    ({"transitions": [{"to": "FALLBACK", "cause": "tracking loss: ..."}]}, 1),
    ({"transitions": [{"to": "SAFE", "cause": "operator retract"}]}, 0),
    ({"loop_delay_periods": {"mismatch": "the loop's measured delay is 2"}}, 2),
    ({"rmse_engaged_N": [0.03, 0.9]}, 3),
    ({"rmse_engaged_N": [0.03, 0.9], "tracks_reference": False}, 0),
    ({"warnings": [{"kind": "lift-off timeout", "message": "lift-off ended by its timeout"}]}, 4),
    ({"rmse_engaged_N": [0.9, 0.9],
      "warnings": [{"kind": "lift-off timeout", "message": "x"}]}, 3),
])
def test_exit_status_table(kw, status):
    out = run_outcome(_summary(**kw), max_rmse_N=0.5)
    assert out["exit_status"] == status and out["reason"]


def test_a_model_of_another_delay_is_refused_before_the_twin_moves(small_model_file, tmp_path,
                                                                    capsys):
    code = main(["run", "--machine", "twin", "--plant", "calibrated", "--simulated-time",
                 "--model", str(small_model_file), "--controller", "adaptive", "--duration-s", "2",
                 "--json", str(tmp_path / "r.json")])
    assert code == 2
    err = capsys.readouterr().err
    assert "loop delay of 1 period(s), but the loop has 2" in err
    assert not (tmp_path / "r.json").exists()  # refused before anything ran


def test_poor_tracking_is_status_3(tmp_path):
    js = tmp_path / "r.json"
    code = main(["run", "--machine", "twin", "--simulated-time", "--controller", "pid",
                 "--duration-s", "6", "--max-rmse-N", "0.001", "--json", str(js)])
    s = json.loads(js.read_text())
    assert code == 3 and s["outcome"]["exit_status"] == 3
    assert "above 0.001 N" in s["outcome"]["reason"]
    assert s["loop_delay_periods"]["engaged_share_at_design"] == 1.0


@pytest.mark.parametrize(("plant", "gains"), [("fast", "registry"), ("calibrated", "calibrated")])
def test_run_drives_with_the_pid_gains_of_its_loop_delay(plant, gains, tmp_path):
    js = tmp_path / "r.json"
    code = main(["run", "--machine", "twin", "--plant", plant, "--simulated-time",
                 "--controller", "pid", "--duration-s", "4", "--json", str(js)])
    s = json.loads(js.read_text())
    assert code == 0 and s["pid_gains"] == gains
    assert max(s["rmse_setpoint_engaged_N"]) < 0.1


@pytest.mark.parametrize("controller", ["pid", "adaptive"])
def test_two_periods_more_delay_holds_or_stops_within_2_s(controller, small_model_file, tmp_path):
    toml = tmp_path / "slow_link.toml"
    toml.write_text("[plant]\ncommand_delay_periods = 2\n")  # the fast twin, d = 3
    js, log = tmp_path / "r.json", tmp_path / "r.parquet"
    args = ["run", "--machine", "twin", "--simulated-time", "--plant", str(toml),
            "--controller", controller, "--duration-s", "10", "--json", str(js)]
    if controller == "adaptive":
        args += ["--model", str(small_model_file)]
        # a model of another delay: refused before the run, the cause named
        assert main(args) == 2 and not js.exists()
        return
    code = main(args + ["--log", str(log)])
    s = json.loads(js.read_text())
    if code == 0:
        assert max(s["rmse_engaged_N"]) <= 0.1
        return
    df = read_run_log(log)
    err = np.abs(df[["setpoint_inner_N", "setpoint_outer_N"]].to_numpy()
                 - df[["force_inner_N", "force_outer_N"]].to_numpy()).max(axis=1)
    running = (df["state"] == "RUNNING").to_numpy()
    start = df["time_s"].to_numpy()[np.argmax(running & (err > 0.5))]
    faults = [t for t in s["transitions"] if t["to"] in ("FALLBACK", "SAFE")]
    assert code == 1 and faults
    assert faults[0]["cause"].startswith(("tracking loss", "loop delay"))
    assert faults[0]["time_s"] - start <= 2.0
    assert s["final_state"] == "SAFE"
