"""The whole workflow on a machine, against the twin's OPC UA server in lock-step (simulated time):
tare -> identify on the machine -> touchdown and engagement -> hold through a web-speed ramp and
a tension step -> lift-off; every state and record checked."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from flexmpc.cli import main
from flexmpc.ident import NarxNet, read_dataset
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.runtime.opcua_server import TwinServer
from flexmpc.runtime.runlog import read_run_log
from flexmpc.runtime.security import ServerSecurity
from flexmpc.runtime.web_profile import WebProfile

pytestmark = pytest.mark.network

RETRACT = (0.0, -2.0)
#: the load cells' zero drift of the twin (0.02 / 0.01 N/K) at a 10 K offset
DRIFT_N = np.array([0.2, 0.1])


def test_tare_identify_engage_hold_lift_off(tmp_path, port, server_thread, capsys):
    params = PlantParams(initial_temperature_offset_K=10.0, temperature_drift_K_per_h=0.0)
    twin = FlexurePrinterTwin(params, seed=0)
    server = TwinServer(twin, port=port, security=ServerSecurity(insecure=True), lock_step=True,
                        start_V=RETRACT, seed=0)
    url = ["--machine", f"opc.tcp://127.0.0.1:{port}", "--insecure"]
    with server_thread(server):
        # 1. tare: the offsets are the cells' zero drift, stored with time and tension
        tare = tmp_path / "tare.json"
        assert main(["tare", *url, "--out", str(tare)]) == 0
        t = json.loads(tare.read_text())
        assert np.allclose(t["offsets_N"], DRIFT_N, atol=0.03)
        assert t["web_tension_N"] == pytest.approx(20.0, abs=0.5) and t["time_utc"]

        # 2. identification on the machine under the supervisor, a validated dataset, a model
        model = tmp_path / "m.npz"
        assert main(["identify", *url, "--tare", str(tare), "--force-range-N", "8", "16",
                     "--max-split-N", "2", "--samples", "2000", "--restarts", "1",
                     "--max-iter", "80", "--no-progress", "--out", str(model)]) == 0
        data_file = tmp_path / "m.data.parquet"
        rec = read_dataset(data_file)
        assert rec.n_samples == 2000
        assert rec.y.max() <= 16.0 + 1.0  # never above the stated force range (+ its margin)
        src = json.loads(pq.read_schema(data_file).metadata[b"flexmpc.source"])
        assert src["machine"].startswith("opc.tcp://") and src["tare"]["offsets_N"] == t["offsets_N"]
        net = NarxNet.load(model)
        assert net.metadata_["data_source"]["machine"] == src["machine"]
        # the chain: the delay the machine measured, the lag the data show (the default twin's
        # is below what 10 ms resolves), the sensor's share unknown (nobody stated it)
        assert net.metadata_["loop_delay_periods"] == params.loop_delay_periods
        assert max(net.metadata_["dominant_lag_s"]) < net.metadata_["dominant_lag_resolution_s"]
        assert (net.metadata_["sensor_filter_s"], net.metadata_["sensor_filter_source"]) == (
            None, "unknown")
        steps_before_run = server.steps

        # 3. run: touchdown, engagement, hold through the web profile, lift-off
        T = server.period_s
        t0 = (steps_before_run + 1) * T
        server.web_profile = WebProfile(
            time_s=t0 + np.array([0.0, 5.0, 8.0, 10.0, 13.0, 15.0, 15.01, 30.0]),
            speed_mm_per_s=np.array([0.0, 0.0, 10.0, 10.0, 0.0, 0.0, 0.0, 0.0]),
            tension_N=np.array([20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 24.0, 24.0]),
        )
        out, log = tmp_path / "run.json", tmp_path / "run.parquet"
        code = main(["run", *url, "--tare", str(tare), "--model", str(model), "--controller",
                     "adaptive", "--duration-s", "18", "--json", str(out), "--log", str(log)])
    s = json.loads(out.read_text())
    assert code == 0, s["transitions"]
    to = [(tr["from"], tr["to"]) for tr in s["transitions"]]
    assert to == [("SAFE", "APPROACH"), ("APPROACH", "RUNNING"), ("RUNNING", "LIFTOFF"),
                  ("LIFTOFF", "DISARMED")], s["transitions"]
    assert s["final_state"] == "DISARMED" and s["stop_cause"] == "run finished"
    e = s["engagement"]
    assert e["model_fit"]["fits"] and e["model_fit"]["samples"] >= 100
    assert all(c is not None for c in e["contact_s"])
    assert max(e["touchdown_overshoot_N"]) < 1.0
    assert 0 < e["engagement_time_s"] < 10.0
    # RMSE after engagement, beside the whole run's (which counts the approach)
    assert max(s["rmse_engaged_N"]) < 0.1 < min(s["rmse_N"])
    web = s["web_transients"]
    assert web["speed_changing"]["periods"] > 300 and web["tension_changing"]["periods"] > 50
    for phase in ("speed_changing", "tension_changing"):  # the hold keeps the force through them
        assert max(web[phase]["rmse_N"]) < 0.1 and max(web[phase]["max_abs_error_N"]) < 1.5
    assert s["status_counts"] and sum(s["status_counts"].values()) > 1000
    assert s["tare"]["offsets_N"] == t["offsets_N"]
    df = read_run_log(log)
    assert len(df) == s["periods"] == s["log_rows"]
    assert list(df["state"].iloc[[0, -1]]) == ["APPROACH", "DISARMED"]
    assert np.allclose(df[["u_inner_V", "u_outer_V"]].to_numpy()[-1], RETRACT)
    assert set(df["state"]) == {"APPROACH", "RUNNING", "LIFTOFF", "DISARMED"}
    print(json.dumps({"engagement": e, "rmse_engaged_N": s["rmse_engaged_N"],
                      "rmse_N": s["rmse_N"], "web_transients": web}))
