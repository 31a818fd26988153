"""ONNX export of the NARX map: onnxruntime against the model, the checker, the command line."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.cli import main
from flexmpc.codegen.onnx_narx import (
    ONNX_FORMAT,
    export_onnx,
    narx_onnx_model,
    narx_windows,
    onnx_predict,
)
from flexmpc.errors import InputError
from flexmpc.ident import MinMaxScaler, NarxConfig, NarxNet
from tests.conftest import examples

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")


def _rel(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.max(np.abs(got - want) / np.abs(want)))


def test_onnxruntime_matches_the_model_on_the_test_split(small_ident, tmp_path):
    net, test = small_ident.model, small_ident.test
    path = export_onnx(net, tmp_path / "m.onnx")
    onnx.checker.check_model(str(path), full_check=True)
    y_past, u_past = narx_windows(test.u, test.y, net.n_y, net.n_u)
    got = onnx_predict(path, y_past, u_past)
    want = net.predict(test.u, test.y)
    assert got.shape == want.shape == (test.n_samples - net.max_lag, 2)
    assert _rel(got, want) <= 1e-6
    # the predictions are forces near the data's, not a trivial map
    assert np.sqrt(np.mean((got - test.y[net.max_lag:]) ** 2)) < 0.2


def test_the_graph_is_double_precision_with_documented_names_and_metadata(small_ident,
                                                                          small_model_file):
    model = narx_onnx_model(small_ident.model)
    g = model.graph
    assert [i.name for i in g.input] == ["y_past_N", "u_past_V"]
    assert [o.name for o in g.output] == ["y_next_N"]
    dbl = onnx.TensorProto.DOUBLE
    assert all(v.type.tensor_type.elem_type == dbl for v in [*g.input, *g.output])
    assert all(t.data_type == dbl for t in g.initializer)
    assert {n.op_type for n in g.node} <= {"Mul", "Add", "Concat", "MatMul", "Tanh"}
    props = {p.key: p.value for p in model.metadata_props}
    assert props["format"] == ONNX_FORMAT
    assert (int(props["n_y"]), int(props["n_u"]), int(props["hidden"])) == (2, 2, 7)
    # the hash of the .npz the model is saved as (model_io's), linking the two files
    assert props["source_arrays_sha256"] == NarxNet.load(small_model_file).metadata_["arrays_sha256"]
    assert float(props["sample_period_s"]) == small_ident.model.sample_period_s == 0.01


@settings(max_examples=examples(15), deadline=None)
@given(
    n_y=st.integers(1, 4), n_u=st.integers(1, 4), hidden=st.integers(1, 12),
    seed=st.integers(0, 2**31 - 1),
)
def test_any_lags_and_hidden_size_export_exactly(tmp_path_factory, n_y, n_u, hidden, seed):
    rng = np.random.default_rng(seed)
    cfg = NarxConfig(n_y=n_y, n_u=n_u, hidden=hidden)
    weights = (rng.normal(size=(hidden, cfg.n_in)), rng.normal(size=hidden),
               rng.normal(size=(2, hidden)), rng.normal(size=2))
    lo_u = rng.uniform(-3, 3, 2)
    lo_y = rng.uniform(0, 20, 2)
    scaler = MinMaxScaler.from_ranges(lo_u, lo_u + rng.uniform(0.5, 5, 2),
                                      lo_y, lo_y + rng.uniform(1, 30, 2))
    net = NarxNet.from_weights(cfg, weights, scaler)
    n = 50
    u = rng.uniform(lo_u, lo_u + 5, size=(n, 2))
    y = rng.uniform(lo_y, lo_y + 30, size=(n, 2))
    path = export_onnx(net, tmp_path_factory.mktemp("onnx") / "m.onnx")
    y_past, u_past = narx_windows(u, y, n_y, n_u)
    assert y_past.shape == (n - cfg.max_lag, 2 * n_y) and u_past.shape == (n - cfg.max_lag, 2 * n_u)
    want = net.predict(u, y)
    assert np.max(np.abs(onnx_predict(path, y_past, u_past) - want)) <= 1e-9 * np.max(np.abs(want))


def test_library_refusals(small_ident, tmp_path):
    with pytest.raises(InputError, match="must end in .onnx"):
        export_onnx(small_ident.model, tmp_path / "m.txt")
    with pytest.raises(InputError, match="not fitted"):
        export_onnx(NarxNet(), tmp_path / "m.onnx")
    with pytest.raises(InputError, match="must be a fitted NarxNet"):
        export_onnx(object(), tmp_path / "m.onnx")
    assert not list(tmp_path.iterdir())


def test_cli_writes_the_model_and_reports_the_check(small_model_file, tmp_path, capsys):
    out = tmp_path / "sub" / "m.onnx"
    assert main(["export-onnx", "--model", str(small_model_file), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "onnxruntime matches the model" in text
    onnx.checker.check_model(str(out))
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")], "temporary file left"


def test_cli_bad_input_exits_2_and_writes_nothing(small_model_file, tmp_path, capsys):
    keep = tmp_path / "keep.onnx"
    keep.write_bytes(b"user file")
    cases = [
        (["--model", str(tmp_path / "missing.npz"), "--out", str(keep)], "does not exist"),
        (["--model", str(small_model_file), "--out", str(tmp_path / "m.npz")],
         "must end in .onnx"),
        (["--model", str(tmp_path), "--out", str(keep)], "must end in .npz"),
        (["--model", str(small_model_file), "--out", str(tmp_path)], "must end in .onnx"),
    ]
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 not a zip")
    cases.append((["--model", str(bad), "--out", str(keep)], "bad.npz"))
    for args, msg in cases:
        assert main(["export-onnx", *args]) == 2, args
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err, (args, err)
    assert keep.read_bytes() == b"user file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.npz", "keep.onnx"]
