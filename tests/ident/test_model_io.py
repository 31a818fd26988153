"""Model files: round trip, and refusal of missing, truncated, tampered, pickled, wrong-shaped
and wrong-version files."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from flexmpc.errors import InputError
from flexmpc.ident import NarxNet
from flexmpc.ident.model_io import FORMAT_VERSION, arrays_sha256


@pytest.fixture()
def model_file(tmp_path, small_net):
    path = tmp_path / "m.npz"
    small_net.save(path, metadata={"training_data_sha256": "ab" * 32, "metrics": {"x_N": 0.1}})
    return path


def _arrays(path):
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _write(path, arrays, **np_kwargs):
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def test_round_trip_gives_identical_predictions(model_file, small_net, twin_record):
    net = NarxNet.load(model_file)
    u, y = twin_record.u[3200:3400], twin_record.y[3200:3400]
    np.testing.assert_array_equal(net.predict(u, y), small_net.predict(u, y))
    np.testing.assert_array_equal(net.simulate(u, y[:2]), small_net.simulate(u, y[:2]))
    assert net.config == small_net.config
    meta = net.metadata_
    assert meta["format_version"] == FORMAT_VERSION
    assert meta["training_data_sha256"] == "ab" * 32
    assert meta["metrics"] == {"x_N": 0.1}
    assert meta["scaling"]["u_min_V"] == small_net.scaler_.u_min_.tolist()


def test_file_holds_no_objects(model_file):
    with np.load(model_file, allow_pickle=False) as npz:
        for key in npz.files:
            assert npz[key].dtype != object


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        NarxNet.load(tmp_path / "none.npz")


def test_truncated_file_is_refused(model_file):
    data = model_file.read_bytes()
    model_file.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated or corrupt"):
        NarxNet.load(model_file)


def test_corrupted_bytes_are_refused(model_file):
    data = bytearray(model_file.read_bytes())
    i = data.find(b"w1.npy")
    # flip a byte in the middle of the archive's payload
    data[i + 200] ^= 0xFF
    model_file.write_bytes(bytes(data))
    with pytest.raises(InputError, match="refused"):
        NarxNet.load(model_file)


def test_tampered_weights_are_refused(model_file):
    arrays = _arrays(model_file)
    arrays["w2"] = arrays["w2"] * 1.01
    _write(model_file, arrays)
    with pytest.raises(InputError, match="arrays_sha256"):
        NarxNet.load(model_file)


def test_tampered_scaling_metadata_is_refused(model_file):
    arrays = _arrays(model_file)
    meta = json.loads(str(arrays["metadata"]))
    meta["scaling"]["y_min_N"] = [0.0, 0.0]
    arrays["metadata"] = np.array(json.dumps(meta))
    _write(model_file, arrays)
    with pytest.raises(InputError, match="scaling"):
        NarxNet.load(model_file)


def test_wrong_shape_is_refused(model_file):
    arrays = _arrays(model_file)
    arrays["w1"] = np.zeros((7, 9))
    meta = json.loads(str(arrays["metadata"]))
    meta["arrays_sha256"] = arrays_sha256(arrays)
    arrays["metadata"] = np.array(json.dumps(meta))
    _write(model_file, arrays)
    with pytest.raises(InputError, match=r"'w1' must have shape \(7, 8\)"):
        NarxNet.load(model_file)


def test_non_finite_weights_are_refused(model_file):
    arrays = _arrays(model_file)
    arrays["b1"] = arrays["b1"].copy()
    arrays["b1"][0] = np.inf
    _write(model_file, arrays)
    with pytest.raises(InputError, match="non-finite"):
        NarxNet.load(model_file)


def test_wrong_dtype_is_refused(model_file):
    arrays = _arrays(model_file)
    arrays["b2"] = arrays["b2"].astype(np.float32)
    _write(model_file, arrays)
    with pytest.raises(InputError, match="float64"):
        NarxNet.load(model_file)


def test_pickled_objects_are_refused(model_file):
    arrays = _arrays(model_file)
    arrays["w1"] = np.array([{"evil": 1}], dtype=object)
    with open(model_file, "wb") as fh:
        np.savez(fh, **arrays, allow_pickle=True)
    with pytest.raises(InputError, match="pickled"):
        NarxNet.load(model_file)


def test_unknown_version_and_extra_arrays_are_refused(model_file, tmp_path):
    arrays = _arrays(model_file)
    meta = json.loads(str(arrays["metadata"]))
    meta["format_version"] = FORMAT_VERSION + 1
    bad = dict(arrays, metadata=np.array(json.dumps(meta)))
    _write(model_file, bad)
    with pytest.raises(InputError, match="format_version"):
        NarxNet.load(model_file)
    other = tmp_path / "extra.npz"
    _write(other, dict(arrays, extra=np.zeros(2)))
    with pytest.raises(InputError, match="unexpected"):
        NarxNet.load(other)


def test_not_a_zip_is_refused(tmp_path):
    path = tmp_path / "junk.npz"
    path.write_bytes(b"this is not a zip file at all")
    with pytest.raises(InputError, match="refused"):
        NarxNet.load(path)
    assert not zipfile.is_zipfile(path)


def test_save_is_atomic_and_checks_the_suffix(tmp_path, small_net):
    with pytest.raises(InputError, match=".npz"):
        small_net.save(tmp_path / "m.txt")
    small_net.save(tmp_path / "m.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]
