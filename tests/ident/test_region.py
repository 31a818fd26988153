"""The working space of identification: static sweep, command region, region-limited pulse
train, the region in the model file, accuracy per force band."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.conftest import examples

from flexmpc.cli import main
from flexmpc.errors import InputError
from flexmpc.ident import NarxConfig, NarxNet, pulse_train
from flexmpc.ident.evaluation import rmse_by_force_band
from flexmpc.ident.model_io import FORMAT_VERSION
from flexmpc.ident.region import (
    CommandRegion,
    find_command_region,
    model_region,
    working_space_vertices_N,
)
from flexmpc.plant import FlexurePrinterTwin, PlantParams

QUIET = dataclasses.replace(PlantParams(), disturbances=False, loadcell_resolution_N=1e-4)


def _static_force_N(twin: FlexurePrinterTwin, u_V) -> np.ndarray:
    """The twin's own static forces (equilibrium at ``u_V``, disturbances off), N."""
    twin.reset(u0_V=np.asarray(u_V, dtype=float))
    return np.mean([twin.step(np.asarray(u_V, dtype=float)) for _ in range(3)], axis=0)


def _static_command_V(twin: FlexurePrinterTwin, f_N, u0=(4.75, 1.0)) -> np.ndarray:
    """The command whose static forces are ``f_N``, by Newton on the twin itself."""
    u = np.array(u0, dtype=float)
    for _ in range(30):
        r = _static_force_N(twin, u) - f_N
        if np.max(np.abs(r)) < 1e-3:
            break
        g = np.column_stack([(_static_force_N(twin, u + h) - _static_force_N(twin, u - h)) / 2e-3
                             for h in (np.array([1e-3, 0]), np.array([0, 1e-3]))])
        u = u - np.linalg.solve(g, r)
    return u


@pytest.fixture(scope="module")
def region():
    return find_command_region(FlexurePrinterTwin(QUIET, seed=0), (6.0, 20.0), 4.0, seed=0)


def test_vertices_are_the_working_space():
    v = working_space_vertices_N((6.0, 20.0), 4.0)
    assert v.shape == (6, 2)
    assert np.all(v >= 6.0) and np.all(v <= 20.0)
    assert np.max(np.abs(v[:, 0] - v[:, 1])) == pytest.approx(4.0)
    # a split wider than the range does not bind: the square
    assert working_space_vertices_N((8.0, 10.0), 5.0).shape == (4, 2)


def test_region_box_holds_the_twins_own_command_for_every_vertex(region):
    twin = FlexurePrinterTwin(QUIET, seed=0)
    box = region.box_V
    for f in working_space_vertices_N((6.0, 20.0), 4.0):
        u = _static_command_V(twin, f)
        assert np.all(u >= box[:, 0]) and np.all(u <= box[:, 1]), (f, u, box)
    assert region.unreachable_N.shape == (0, 2)
    assert region.static_map.quadratic
    assert region.static_map.max_fit_error_N() < 0.5


@settings(max_examples=examples(25), deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_accepts_follows_the_true_static_forces(region, a, b):
    twin = FlexurePrinterTwin(QUIET, seed=0)
    box = region.box_V
    u = box[:, 0] + np.array([a, b]) * (box[:, 1] - box[:, 0])
    f = _static_force_N(twin, u)
    fit_err = region.static_map.max_fit_error_N() + 0.05
    inside = (np.all((f > 6.0 + fit_err) & (f < 20.0 - fit_err))
              and abs(f[0] - f[1]) < 4.0 - fit_err)
    outside = (np.any((f < 6.0 - fit_err) | (f > 20.0 + fit_err))
               or abs(f[0] - f[1]) > 4.0 + fit_err)
    ok = bool(region.accepts(u[None])[0])
    if inside:
        assert ok
    if outside:
        assert not ok


def test_unreachable_points_are_reported():
    r = find_command_region(FlexurePrinterTwin(QUIET, seed=0), (2.0, 40.0), 10.0, seed=0)
    assert len(r.unreachable_N) > 0
    assert np.all(r.unreachable_N[:, 0] >= 2.0 - 1e-9)
    assert np.all(r.box_V[:, 0] >= FlexurePrinterTwin().input_limits_V[:, 0])
    assert np.all(r.box_V[:, 1] <= FlexurePrinterTwin().input_limits_V[:, 1])


@pytest.mark.parametrize("bad", [(20.0, 6.0), (float("nan"), 10.0), (0.0, 10.0), (6.0, 1e6)])
def test_bad_force_range_is_refused(bad):
    with pytest.raises(InputError, match="force_range_N"):
        find_command_region(FlexurePrinterTwin(seed=0), bad, 4.0)


def test_pulse_train_keeps_only_accepted_pulses(region):
    u = pulse_train(3000, ranges_V=region.box_V, seed=1, accept=region.accepts)
    assert u.shape == (3000, 2)
    assert np.all(region.accepts(u))
    assert np.array_equal(u, pulse_train(3000, ranges_V=region.box_V, seed=1,
                                         accept=region.accepts))
    # both channels still span most of the box
    span = (u.max(axis=0) - u.min(axis=0)) / (region.box_V[:, 1] - region.box_V[:, 0])
    assert np.all(span > 0.6)
    with pytest.raises(InputError, match="too few"):
        pulse_train(300, ranges_V=region.box_V, seed=1, accept=lambda a: np.zeros(len(a), bool))


def test_region_round_trips_and_is_validated(region):
    again = CommandRegion.from_dict(json.loads(json.dumps(region.to_dict())))
    assert np.array_equal(again.box_V, region.box_V)
    assert again.force_range_N == region.force_range_N
    assert np.array_equal(again.accepts(region.static_map.u_V), region.accepts(region.static_map.u_V))
    bad = region.to_dict()
    bad["box_V"] = [[5.0, 4.0], [0.0, 1.0]]
    with pytest.raises(InputError, match="region"):
        CommandRegion.from_dict(bad)


def test_rmse_by_force_band_by_hand():
    y = np.array([[1.0, 5.0], [1.5, 5.5], [3.0, 5.9]])
    e = np.array([[0.1, 0.3], [0.3, 0.0], [0.2, 0.4]])
    rows = rmse_by_force_band(e, y, band_N=2.0)
    assert [r["band_N"] for r in rows] == [[0.0, 2.0], [2.0, 4.0], [4.0, 6.0]]
    assert rows[0]["n"] == [2, 0] and rows[0]["rmse_N"][1] is None
    assert rows[0]["rmse_N"][0] == pytest.approx(np.sqrt((0.01 + 0.09) / 2))
    assert rows[1]["rmse_N"][0] == pytest.approx(0.2)
    assert rows[2]["n"] == [0, 3]
    assert rows[2]["rmse_N"][1] == pytest.approx(np.sqrt((0.09 + 0.16) / 3))


def test_identify_covers_the_working_space_and_records_it(tmp_path):
    out = tmp_path / "m.npz"
    js = tmp_path / "id.json"
    rc = main(["identify", "--samples", "4000", "--seed", "0", "--restarts", "1", "--max-iter",
               "20", "--force-range-N", "8", "16", "--max-split-N", "2", "--out", str(out),
               "--json", str(js), "--no-progress"])
    assert rc == 0
    net = NarxNet.load(out)
    reg = model_region(net)
    assert reg.source == "static_sweep" and reg.force_range_N == (8.0, 16.0)
    assert reg.max_split_N == 2.0
    # the scaling (the model's box) lies inside the region's box: only accepted pulses ran
    assert np.all(net.scaler_.u_min_ >= reg.box_V[:, 0] - 1e-12)
    assert np.all(net.scaler_.u_max_ <= reg.box_V[:, 1] + 1e-12)
    summary = json.loads(js.read_text())
    bands = summary["one_step_rmse_by_band_N"]
    assert sum(sum(b["n"]) for b in bands) == 2 * summary["n_test"] - 2 * net.max_lag


def test_identify_refuses_a_bad_working_space(tmp_path, capsys):
    rc = main(["identify", "--samples", "400", "--force-range-N", "20", "6",
               "--out", str(tmp_path / "m.npz")])
    assert rc == 2
    assert "--force-range-N" in capsys.readouterr().err
    assert not (tmp_path / "m.npz").exists()


def test_format_version_1_files_still_load(tmp_path):
    rng = np.random.default_rng(0)
    u = rng.uniform([4.0, 0.5], [5.5, 1.5], (400, 2))
    y = 10 + u @ np.array([[2.0, 0.5], [0.5, 2.0]]) + rng.normal(0, 0.01, (400, 2))
    net = NarxNet(NarxConfig(max_iter=5, restarts=1)).fit(u, y)
    path = net.save(tmp_path / "v4.npz")
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(str(arrays["metadata"]))
    assert meta["format_version"] == FORMAT_VERSION and meta["region"]["source"] == "scaling"
    meta["format_version"] = 1
    del meta["region"]
    arrays["metadata"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    old = tmp_path / "v1.npz"
    old.write_bytes(buf.getvalue())
    again = NarxNet.load(old)
    assert np.array_equal(model_region(again).box_V[:, 0], net.scaler_.u_min_)
    meta["format_version"] = FORMAT_VERSION + 1  # a version newer than this flexmpc writes
    arrays["metadata"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    (tmp_path / "newer.npz").write_bytes(buf.getvalue())
    with pytest.raises(InputError, match=f"format_version {FORMAT_VERSION + 1}"):
        NarxNet.load(tmp_path / "newer.npz")
