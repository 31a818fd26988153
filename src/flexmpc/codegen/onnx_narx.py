"""ONNX export of an identified NARX model: one step of the map, scaling included, in float64.

The graph (``flexmpc export-onnx``) computes, for a batch of ``m`` rows,

.. code-block:: text

    y_past_N (m, 2 n_y) ──scale──┐
                                 ├─ concat ─ MatMul W1ᵀ + b1 ─ tanh ─ MatMul W2ᵀ + b2 ─ unscale ─ y_next_N (m, 2)
    u_past_V (m, 2 n_u) ──scale──┘

with ``y_past_N = [y(k-1), ..., y(k-n_y)]`` (forces, N, each an (inner, outer) pair) and
``u_past_V = [u(k-1), ..., u(k-n_u)]`` (commands, V); ``y_next_N`` is the network's ``y(k)``, N.
It is the same map as :meth:`flexmpc.ident.NarxNet.predict`, the scaling to [-1, 1] written as
one multiply and one add per entry.  Only the operators ``Mul``, ``Add``, ``Concat``,
``MatMul`` and ``Tanh`` appear, so any ONNX runtime (or a ten-line translator into CasADi, see
``examples/onnx_in_do_mpc.py``) evaluates it.

The model's ``metadata_props`` carry ``format`` (``flexmpc-narx-onnx``), ``n_y``, ``n_u``,
``hidden``, ``scaling`` (JSON of the ranges), ``source_arrays_sha256`` (the ``arrays_sha256`` of
the ``.npz`` it came from) and, where the model records it, ``sample_period_s``.

``onnx`` and ``onnxruntime`` are optional (``pip install 'flexmpc[onnx]'``); they are imported
only when a function here needs them.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from flexmpc import __version__
from flexmpc._io import atomic_open
from flexmpc.errors import InputError
from flexmpc.ident import NarxNet
from flexmpc.ident.features import lagged_features
from flexmpc.ident.model_io import arrays_sha256
from flexmpc.ident.scaling import as_signal

__all__ = [
    "ONNX_FORMAT",
    "ONNX_OPSET",
    "ONNX_INPUTS",
    "ONNX_OUTPUT",
    "narx_onnx_model",
    "export_onnx",
    "narx_windows",
    "onnx_predict",
]

#: ``metadata_props["format"]`` of the exported models.
ONNX_FORMAT = "flexmpc-narx-onnx"
#: The ONNX operator set the graph is written for.
ONNX_OPSET = 17
#: Input names of the graph: past forces (N) and past commands (V).
ONNX_INPUTS = ("y_past_N", "u_past_V")
#: Output name of the graph: the next forces, N.
ONNX_OUTPUT = "y_next_N"

_IR_VERSION = 8  # readable by every onnxruntime since 1.10


def _need(module: str):
    try:
        return importlib.import_module(module)
    except ImportError:
        raise InputError(
            f"the ONNX export needs the {module!r} package, which is not installed: "
            "pip install 'flexmpc[onnx]'"
        ) from None


def _fitted(net: Any) -> None:
    if not isinstance(net, NarxNet):
        raise InputError(f"model must be a fitted NarxNet, got {type(net).__name__}")
    net.weights_  # raises InputError if not fitted  # noqa: B018


def narx_windows(u_V: np.ndarray, y_N: np.ndarray, n_y: int, n_u: int) -> tuple[np.ndarray, np.ndarray]:
    """The graph's inputs for every sample of a record that has a full history.

    Parameters
    ----------
    u_V, y_N : ndarray, shape (n, 2)
        The record: commands, V, and measured forces, N.
    n_y, n_u : int
        Output and input lags of the model.

    Returns
    -------
    y_past_N : ndarray, shape (n - max(n_y, n_u), 2 n_y)
        Row ``i`` holds ``y(k-1), ..., y(k-n_y)`` of sample ``k = max(n_y, n_u) + i``, N.
    u_past_V : ndarray, shape (n - max(n_y, n_u), 2 n_u)
        ``u(k-1), ..., u(k-n_u)``, V.
    """
    lag = max(n_y, n_u)
    u = as_signal("u_V", u_V, min_rows=lag + 1)
    y = as_signal("y_N", y_N, min_rows=lag + 1)
    if u.shape != y.shape:
        raise InputError(f"u_V and y_N must have the same shape, got {u.shape} and {y.shape}")
    x = lagged_features(u, y, n_y, n_u)
    return np.ascontiguousarray(x[:, : 2 * n_y]), np.ascontiguousarray(x[:, 2 * n_y :])


def narx_onnx_model(net: Any):
    """The ONNX graph of one step of ``net``'s map, scaling included, float64 throughout.

    Parameters
    ----------
    net : NarxNet
        A fitted network.

    Returns
    -------
    onnx.ModelProto
        Inputs ``y_past_N`` (batch, 2 n_y) and ``u_past_V`` (batch, 2 n_u), output
        ``y_next_N`` (batch, 2), all double; checked by :func:`onnx.checker.check_model`.
    """
    _fitted(net)
    onnx = _need("onnx")
    from onnx import TensorProto, helper, numpy_helper  # lazy: optional dependency onnx

    w1, b1, w2, b2 = (np.asarray(a, dtype=np.float64) for a in net.weights_)
    sc = net.scaler_
    n_y, n_u = net.n_y, net.n_u
    # scaled = x * gain + offset reproduces 2 (x - min) / (max - min) - 1; its inverse for y
    y_gain = 2.0 / (sc.y_max_ - sc.y_min_)
    y_off = -2.0 * sc.y_min_ / (sc.y_max_ - sc.y_min_) - 1.0
    u_gain = 2.0 / (sc.u_max_ - sc.u_min_)
    u_off = -2.0 * sc.u_min_ / (sc.u_max_ - sc.u_min_) - 1.0
    half = 0.5 * (sc.y_max_ - sc.y_min_)
    consts = {
        "y_gain": np.tile(y_gain, n_y),
        "y_offset": np.tile(y_off, n_y),
        "u_gain": np.tile(u_gain, n_u),
        "u_offset": np.tile(u_off, n_u),
        "w1_t": w1.T,
        "b1": b1,
        "w2_t": w2.T,
        "b2": b2,
        "out_gain": half,
        "out_offset": half + sc.y_min_,
    }
    inits = [
        numpy_helper.from_array(np.ascontiguousarray(v, dtype=np.float64), name=k)
        for k, v in consts.items()
    ]
    nodes = [
        helper.make_node("Mul", ["y_past_N", "y_gain"], ["y_scaled_gain"]),
        helper.make_node("Add", ["y_scaled_gain", "y_offset"], ["y_past_scaled"]),
        helper.make_node("Mul", ["u_past_V", "u_gain"], ["u_scaled_gain"]),
        helper.make_node("Add", ["u_scaled_gain", "u_offset"], ["u_past_scaled"]),
        helper.make_node("Concat", ["y_past_scaled", "u_past_scaled"], ["features"], axis=1),
        helper.make_node("MatMul", ["features", "w1_t"], ["hidden_lin"]),
        helper.make_node("Add", ["hidden_lin", "b1"], ["hidden_pre"]),
        helper.make_node("Tanh", ["hidden_pre"], ["hidden"]),
        helper.make_node("MatMul", ["hidden", "w2_t"], ["out_lin"]),
        helper.make_node("Add", ["out_lin", "b2"], ["y_next_scaled"]),
        helper.make_node("Mul", ["y_next_scaled", "out_gain"], ["y_next_gain"]),
        helper.make_node("Add", ["y_next_gain", "out_offset"], [ONNX_OUTPUT]),
    ]
    graph = helper.make_graph(
        nodes,
        "narx_step",
        inputs=[
            helper.make_tensor_value_info("y_past_N", TensorProto.DOUBLE, ["batch", 2 * n_y]),
            helper.make_tensor_value_info("u_past_V", TensorProto.DOUBLE, ["batch", 2 * n_u]),
        ],
        outputs=[helper.make_tensor_value_info(ONNX_OUTPUT, TensorProto.DOUBLE, ["batch", 2])],
        initializer=inits,
        doc_string=(
            f"One step of a NARX network (n_y={n_y}, n_u={n_u}, hidden={net.hidden}): "
            "y_past_N = [y(k-1) inner, outer, ..., y(k-n_y) inner, outer] in N, "
            "u_past_V = [u(k-1) inner, outer, ..., u(k-n_u) inner, outer] in V; "
            "y_next_N = y(k) inner, outer in N."
        ),
    )
    model = helper.make_model(
        graph,
        producer_name="flexmpc",
        producer_version=__version__,
        opset_imports=[helper.make_opsetid("", ONNX_OPSET)],
        ir_version=_IR_VERSION,
    )
    meta = {
        "format": ONNX_FORMAT,
        "n_y": str(n_y),
        "n_u": str(n_u),
        "hidden": str(net.hidden),
        "scaling": json.dumps(sc.to_dict()),
        "source_arrays_sha256": arrays_sha256({
            "w1": w1, "b1": b1, "w2": w2, "b2": b2, "u_min": sc.u_min_, "u_max": sc.u_max_,
            "y_min": sc.y_min_, "y_max": sc.y_max_,
        }),
    }
    period = getattr(net, "sample_period_s", None)
    if period is not None:
        meta["sample_period_s"] = repr(float(period))  # one step of the map, s
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model, full_check=True)
    return model


def export_onnx(net: Any, path: str | Path) -> Path:
    """Write ``net``'s one-step map as an ONNX file, atomically.

    Parameters
    ----------
    net : NarxNet
        A fitted network (e.g. ``NarxNet.load("m.npz")``).
    path : path ending in ``.onnx``

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        For a path without the ``.onnx`` suffix, an unfitted network or a missing ``onnx``
        package.

    Examples
    --------
    >>> export_onnx(NarxNet.load("m.npz"), "m.onnx")          # doctest: +SKIP
    """
    path = Path(path)
    if path.suffix.lower() != ".onnx":
        raise InputError(f"ONNX path {str(path)!r} must end in .onnx")
    if path.is_dir():
        raise InputError(f"ONNX path {str(path)!r} is a directory, not a file")
    model = narx_onnx_model(net)
    with atomic_open(path, "wb") as fh:
        fh.write(model.SerializeToString())
    return path


def onnx_predict(path: str | Path, y_past_N: np.ndarray, u_past_V: np.ndarray) -> np.ndarray:
    """Evaluate an exported model with ``onnxruntime``.

    Parameters
    ----------
    path : path of the ``.onnx`` file
    y_past_N : ndarray, shape (m, 2 n_y)
    u_past_V : ndarray, shape (m, 2 n_u)
        As :func:`narx_windows` gives them.

    Returns
    -------
    ndarray, shape (m, 2)
        ``y_next_N``, N.
    """
    ort = _need("onnxruntime")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {
        "y_past_N": np.ascontiguousarray(y_past_N, dtype=np.float64),
        "u_past_V": np.ascontiguousarray(u_past_V, dtype=np.float64),
    }
    (out,) = sess.run([ONNX_OUTPUT], feeds)
    return np.asarray(out)
