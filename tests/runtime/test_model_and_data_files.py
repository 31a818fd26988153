"""Bad files never reach the loop: corrupt, wrong-shaped and hostile model files; malformed data."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.cli import main
from flexmpc.errors import InputError
from flexmpc.runtime.model_file import check_npz, load_model

MARKER_NAME = "pickle-was-executed"


class _Hostile:
    """Unpickling this runs code: it would create a marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.fixture
def valid_model(tmp_path):
    """A small valid model file written by the model's own ``save``."""
    try:
        from flexmpc.ident import MinMaxScaler, NarxConfig, NarxNet
        cfg = NarxConfig()
        rng = np.random.default_rng(0)
        weights = (
            rng.normal(size=(cfg.hidden, cfg.n_in)), rng.normal(size=cfg.hidden),
            rng.normal(size=(2, cfg.hidden)), rng.normal(size=2),
        )
        scaler = MinMaxScaler.from_ranges(
            np.array([0.0, -3.0]), np.array([7.0, 4.0]), np.zeros(2), np.full(2, 30.0)
        )
        path = tmp_path / "model.npz"
        NarxNet.from_weights(cfg, weights, scaler).save(path)
    except (ImportError, AttributeError, TypeError) as exc:  # the model API is not there
        pytest.skip(f"no NarxNet to build a model file with: {exc}")
    return path


def test_a_valid_model_loads(valid_model):
    net = load_model(valid_model)
    assert type(net).__name__ == "NarxNet"


def test_corrupt_model_file_is_refused(tmp_path):
    p = tmp_path / "corrupt.npz"
    p.write_bytes(b"PK\x03\x04 this is not a zip archive at all" * 10)
    with pytest.raises(InputError, match=r"--model .*corrupt.npz.* not a readable .npz"):
        load_model(p)


def test_truncated_model_file_is_refused(valid_model, tmp_path):
    data = valid_model.read_bytes()
    p = tmp_path / "truncated.npz"
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="--model"):
        load_model(p)


def test_wrong_shaped_model_file_is_refused(valid_model, tmp_path):
    with np.load(valid_model, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["w1"] = np.zeros((arrays["w1"].shape[0] + 1, arrays["w1"].shape[1]))
    p = tmp_path / "wrong_shape.npz"
    np.savez(p, **arrays)
    with pytest.raises(InputError, match="shape"):
        load_model(p)


def test_nan_weight_is_refused(valid_model, tmp_path):
    with np.load(valid_model, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["b2"] = np.array([np.nan, 0.0])
    p = tmp_path / "nan.npz"
    np.savez(p, **arrays)
    with pytest.raises(InputError, match="NaN or inf"):
        load_model(p)


def test_hostile_pickle_is_never_executed(tmp_path):
    marker = tmp_path / MARKER_NAME
    p = tmp_path / "hostile.npz"
    np.savez(p, w1=np.zeros((7, 8)), evil=np.array([_Hostile(marker)], dtype=object))
    assert not marker.exists()
    with pytest.raises(InputError, match="pickle"):
        check_npz(p)
    with pytest.raises(InputError, match="pickle"):
        load_model(p)
    assert not marker.exists(), "the pickle in the model file was executed"


def test_run_refuses_a_hostile_model_before_connecting(tmp_path, capsys):
    marker = tmp_path / MARKER_NAME
    p = tmp_path / "hostile.npz"
    np.savez(p, evil=np.array([_Hostile(marker)], dtype=object))
    out = tmp_path / "run.json"
    rc = main(["run", "--machine", "twin", "--model", str(p), "--controller", "constant",
               "--u-V", "4.75", "1.0", "--duration-s", "1", "--json", str(out)])
    assert rc == 2
    assert not marker.exists()
    assert not out.exists(), "the run started despite the bad model"
    assert "pickle" in capsys.readouterr().err


@pytest.mark.parametrize(
    "text, message",
    [
        ("time_s,ref_inner_N,ref_outer_N\n0,12,12\n1,nan,12\n", "row 2, column 'ref_inner_N'"),
        ("time_s,ref_inner_N,ref_outer_N\n0,12,12\n0,13,13\n", "column 'time_s'"),
        ("time_s,ref_inner_N\n0,12\n", "no column 'ref_outer_N'"),
        ("time_s,ref_inner_N,ref_outer_N\n0,12,abc\n", "non-numeric"),
    ],
)
def test_run_refuses_a_malformed_reference_profile(tmp_path, capsys, text, message):
    ref = tmp_path / "profile.csv"
    ref.write_text(text)
    out = tmp_path / "run.json"
    rc = main(["run", "--machine", "twin", "--controller", "constant", "--u-V", "4.75", "1.0",
               "--reference", str(ref), "--duration-s", "1", "--json", str(out)])
    assert rc == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_malformed_dataset_is_refused_with_row_and_column(tmp_path):
    ident = pytest.importorskip("flexmpc.ident")
    if not hasattr(ident, "read_dataset"):
        pytest.skip("no dataset reader")
    import pandas as pd

    n = 400
    t = np.arange(n) * 0.01
    frame = pd.DataFrame({"time_s": t, "u_inner_V": 4.75, "u_outer_V": 1.0,
                          "force_inner_N": 12.0, "force_outer_N": 12.0})
    frame.loc[123, "force_outer_N"] = np.nan
    p = tmp_path / "data.parquet"
    frame.to_parquet(p)
    with pytest.raises(InputError, match="force_outer_N") as info:
        ident.read_dataset(p, period_s=0.01)
    assert "123" in str(info.value)


def test_a_plain_npy_or_pickle_file_named_npz_is_refused(tmp_path):
    p = tmp_path / "single.npz"
    with open(p, "wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(InputError, match="single array"):
        check_npz(p)
    q = tmp_path / "pickle.npz"
    import pickle

    q.write_bytes(pickle.dumps(_Hostile(tmp_path / MARKER_NAME)))
    with pytest.raises(InputError, match="--model"):
        check_npz(q)
    assert not (tmp_path / MARKER_NAME).exists()


# --------------------------------------- issue 22, D13: sizes checked before allocating
def _npy(shape, descr: str = "<f8", data: bytes = b"") -> bytes:
    """An ``.npy`` file whose header declares ``shape`` (``data`` after it, however much)."""
    header = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape!r}, }}".encode()
    header += b" " * (-(10 + len(header) + 1) % 64) + b"\n"  # aligned to 64, as numpy writes
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + data


def test_an_npy_header_declaring_terabytes_is_refused_before_allocating(valid_model, tmp_path,
                                                                        capsys):
    import zipfile

    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(valid_model) as src, zipfile.ZipFile(bomb, "w") as dst:
        for name in src.namelist():  # a valid model, but w1's header declares 7.28 TiB
            dst.writestr(name, _npy((10**12,)) if name == "w1.npy" else src.read(name))
    assert bomb.stat().st_size < 8000
    rc = main(["simulate", "--controller", "adaptive", "--model", str(bomb),
               "--duration-s", "0.1"])
    err = capsys.readouterr().err
    assert rc == 2 and "--model" in err and "'w1'" in err, err
    assert "declares an array of 8000000000000 bytes" in err and "64 MiB" in err, err
    from flexmpc.ident import NarxNet

    with pytest.raises(InputError, match="declares an array"):
        NarxNet.load(bomb)


def test_a_member_that_inflates_past_its_cap_is_refused_before_inflating(valid_model, tmp_path,
                                                                         capsys, monkeypatch):
    import zipfile

    import flexmpc._io as io_

    monkeypatch.setattr(io_, "MAX_NPZ_MEMBER_BYTES", 1 << 20, raising=False)
    bomb = tmp_path / "inflates.npz"
    with zipfile.ZipFile(valid_model) as src, \
            zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as dst:
        for name in src.namelist():  # b1 of 2 MiB of zeros: a few kB deflated
            dst.writestr(name, _npy((1 << 18,), data=bytes(2 << 20)) if name == "b1.npy"
                         else src.read(name))
    assert bomb.stat().st_size < 20_000
    inflated: list[int] = []
    real_read = zipfile.ZipExtFile.read

    def counting_read(self, n=-1):
        data = real_read(self, n)
        inflated.append(len(data))
        return data

    monkeypatch.setattr(zipfile.ZipExtFile, "read", counting_read)
    rc = main(["simulate", "--controller", "adaptive", "--model", str(bomb),
               "--duration-s", "0.1"])
    err = capsys.readouterr().err
    assert rc == 2 and "'b1'" in err and "inflates to" in err and "1 MiB" in err, err
    assert sum(inflated) < 1 << 20  # refused from the zip directory, not after inflating
