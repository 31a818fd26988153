"""The comparison at equal information (benchmarks/equal_information.py), quick: the calibrated
twin, a small model of the default lag order, two paired seeds, the nominal machine."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from flexmpc.ident import identify_on_plant
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.plant.params import plant_variant

ROOT = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location(
        "equal_information", ROOT / "benchmarks" / "equal_information.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("eq")
    res = identify_on_plant(FlexurePrinterTwin(plant_variant("calibrated"), seed=0),
                            n_samples=4000, seed=0)
    assert res.model.config.n_u == 3  # the calibrated loop's delay + 1
    model = res.model.save(tmp / "m.npz")
    out = tmp / "eq.json"
    assert _bench().main(["--model", str(model), "--out", str(out), "--seeds", "10", "11",
                          "--machines", "nominal"]) == 0
    return json.loads(out.read_text())


def test_every_cell_has_its_metrics_and_adaptives_verdict(table):
    b = _bench()
    rows = table["table"]
    assert len(rows) == len(b.CONTROLLERS) * len(b.REFERENCES)
    assert table["preview_steps"] == 7 and table["seeds"] == [10, 11]
    for r in rows:
        for m in ("rmse_N", "rmse_true_N", "line_width_um"):
            assert r[m] > 0 and r[f"{m}_spread"] is not None
        assert ("overshoot_pct" in r) == (r["reference"] == "step")
        if r["controller"] != "adaptive":
            assert r["adaptive_vs_rmse_N"]["n_seeds"] == 2


def test_the_mpc_beats_the_pid_on_steps_and_the_2dof_pid_keeps_its_bound(table):
    cell = {(r["controller"], r["reference"]): r for r in table["table"]}
    assert cell[("adaptive", "step")]["rmse_N"] < cell[("pid", "step")]["rmse_N"]
    # tuned under the 30 % bound on seeds 0, 1: within a few points of it on held-out seeds
    assert cell[("pid-2dof", "step")]["overshoot_pct"] <= 35.0
