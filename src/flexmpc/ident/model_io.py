"""Model files of :class:`~flexmpc.ident.NarxNet`: ``.npz`` without pickle, JSON metadata.

Layout (format ``flexmpc-narx``, version 4): float64 arrays ``w1`` (hidden, n_in), ``b1``
(hidden,), ``w2`` (2, hidden), ``b2`` (2,), ``u_min``, ``u_max``, ``y_min``, ``y_max`` (2,);
int64 ``lags`` = [n_y, n_u]; and ``metadata``, a 0-d unicode array holding a JSON object with
``format``, ``format_version``, ``n_y``, ``n_u``, ``hidden``, ``scaling``, ``config``,
``region`` (version 2), ``loop_delay_periods`` (version 3: the loop delay of the record it was
fitted on, periods; ``null`` where unknown), ``dominant_lag_s`` (version 4: the dominant lag of
each end's reading, [inner, outer] s, or ``null``), ``dominant_lag_resolution_s`` (the smallest
lag the record resolves, s, or ``null``), ``sensor_filter_s`` (the load cell's filter time
constant, s, or ``null``) and ``sensor_filter_source`` (``"option"``, ``"twin"`` or
``"unknown"``; :mod:`flexmpc.ident.chain`), ``arrays_sha256`` (of the arrays above) and optional
``training_data_sha256``, ``plant_params``, ``metrics`` and ``fit_info``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from flexmpc import _io
from flexmpc._io import atomic_path, check_path, load_npz
from flexmpc._json import jsonable
from flexmpc._limits import MAX_SENSOR_FILTER_S
from flexmpc.errors import InputError
from flexmpc.ident.config import NarxConfig
from flexmpc.ident.region import CommandRegion, model_region
from flexmpc.ident.scaling import MinMaxScaler

__all__ = ["FORMAT", "FORMAT_VERSION", "NarxFile", "SENSOR_FILTER_SOURCES", "UNKNOWN_CHAIN",
           "save_narx", "read_narx", "arrays_sha256", "sniff_file_kind"]

FORMAT = "flexmpc-narx"
#: Version 2 adds ``region`` (the command box and the force range it covers, see
#: :class:`~flexmpc.ident.region.CommandRegion`); version 1 files still load, their region
#: taken from the scaling.  Version 3 adds ``loop_delay_periods`` (older files: not known, so
#: not checked against the loop).  Version 4 adds the chain: ``dominant_lag_s``,
#: ``dominant_lag_resolution_s``, ``sensor_filter_s`` and ``sensor_filter_source`` (older
#: files: all unknown, as :data:`UNKNOWN_CHAIN`).
FORMAT_VERSION = 4
READABLE_VERSIONS = (1, 2, 3, 4)
#: The chain entries of a model file that does not know them (versions 1-3, or a fit whose
#: record showed no lag and whose sensor was not stated).
UNKNOWN_CHAIN: dict[str, Any] = {"dominant_lag_s": None, "dominant_lag_resolution_s": None,
                                 "sensor_filter_s": None, "sensor_filter_source": "unknown"}
#: Where a file's ``sensor_filter_s`` comes from: the user's statement of the conditioner's
#: setting, the twin's plant model, or nowhere (:mod:`flexmpc.ident.chain`).
SENSOR_FILTER_SOURCES: tuple[str, ...] = ("option", "twin", "unknown")
_FLOAT_KEYS = ("w1", "b1", "w2", "b2", "u_min", "u_max", "y_min", "y_max")
_KEYS = frozenset(_FLOAT_KEYS + ("lags", "metadata"))


def arrays_sha256(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over the float arrays of a model file, in a fixed order, as little-endian float64."""
    h = hashlib.sha256()
    for key in _FLOAT_KEYS:
        a = np.ascontiguousarray(arrays[key], dtype="<f8")
        h.update(key.encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_narx(net: Any, path: str | Path, *, metadata: dict[str, Any] | None = None) -> Path:
    """Write a fitted ``NarxNet`` to ``path`` atomically; see the module docstring for the layout.

    Parameters
    ----------
    net : NarxNet
        A fitted network.
    path : path ending in ``.npz``
    metadata : dict, optional
        JSON-ready entries merged over ``net.metadata_`` (e.g. ``training_data_sha256``,
        ``plant_params``, ``metrics``).

    Returns
    -------
    Path
    """
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise InputError(f"model path {str(path)!r} must end in .npz")
    w1, b1, w2, b2 = net.weights_
    sc = net.scaler_
    arrays = {
        "w1": w1, "b1": b1, "w2": w2, "b2": b2,
        "u_min": sc.u_min_, "u_max": sc.u_max_, "y_min": sc.y_min_, "y_max": sc.y_max_,
    }
    arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()}
    meta: dict[str, Any] = {}
    meta.update(net.metadata_)
    if metadata:
        meta.update(metadata)
    if meta.get("region") is None:
        meta["region"] = model_region(net).to_dict()
    meta.setdefault("loop_delay_periods", None)
    for key, value in UNKNOWN_CHAIN.items():
        meta.setdefault(key, value)
    _check_chain(meta, lambda why: InputError(f"model metadata refused: {why}"))
    if getattr(net, "fit_info_", None) is not None and "fit_info" not in meta:
        meta["fit_info"] = net.fit_info_
    meta.update(
        {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "n_y": net.n_y,
            "n_u": net.n_u,
            "hidden": net.hidden,
            "scaling": sc.to_dict(),
            "config": dataclasses.asdict(net.config),
            "arrays_sha256": arrays_sha256(arrays),
        }
    )
    text = json.dumps(jsonable(meta), allow_nan=False, sort_keys=True)
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                **arrays,
                lags=np.array([net.n_y, net.n_u], dtype=np.int64),
                metadata=np.array(text),
            )
    return path


def sniff_file_kind(data: bytes) -> str:
    """What the first bytes of a file say it is: ``zip``, ``npy``, ``pickle``, ``empty`` or ``other``."""
    if not data:
        return "empty"
    if data[:4] in (b"PK\x03\x04", b"PK\x05\x06"):
        return "zip"
    if data[:6] == b"\x93NUMPY":
        return "npy"
    if len(data) >= 2 and data[0] == 0x80 and 2 <= data[1] <= 5 and data.rstrip()[-1:] == b".":
        return "pickle"
    return "other"


def _bad(path: Path, why: str) -> InputError:
    return InputError(f"model file {str(path)!r} refused: {why}")


class NarxFile(NamedTuple):
    """The validated contents of a model file, from which ``NarxNet.from_weights`` builds the
    network (this module does not import the network class, which imports this module)."""
    config: NarxConfig
    weights: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    scaler: MinMaxScaler
    metadata: dict[str, Any]


def read_narx(path: str | Path) -> NarxFile:
    """Read and validate a model file written by :func:`save_narx`
    (:meth:`flexmpc.ident.NarxNet.load` builds the network from it).

    Checks: a readable zip of exactly the expected arrays, no pickled objects, float64 arrays of
    the shapes implied by the lags and hidden size, finite values, scaling ranges with max > min,
    a known format and version, metadata consistent with the arrays and an intact
    ``arrays_sha256``.

    Returns
    -------
    NarxFile

    Raises
    ------
    InputError
        Naming the file and the first failed check.
    """
    path = check_path(path, "model file")
    data = _io.read_bounded(path, max_bytes=_io.MAX_NPZ_BYTES, what="model file")
    kind = sniff_file_kind(data)
    if kind != "zip":
        raise _bad(path, {"pickle": "it is a Python pickle, which is never loaded",
                          "npy": "it is a single .npy array, not an .npz model archive",
                          "empty": "it is empty"}.get(kind, "it is not an .npz (zip) archive"))
    try:
        arrays = load_npz(path, what="model file")
    except InputError as exc:
        raise _bad(path, str(exc).replace(f"model file {str(path)!r}", "", 1).lstrip(": ")
                   ) from None
    keys = set(arrays)
    if keys != _KEYS:
        missing = sorted(_KEYS - keys)
        extra = sorted(keys - _KEYS)
        raise _bad(path, f"arrays missing {missing}, unexpected {extra}")

    meta_arr = arrays["metadata"]
    if meta_arr.dtype.kind != "U" or meta_arr.ndim != 0:
        raise _bad(path, f"metadata must be a 0-d unicode string, got {meta_arr.dtype} {meta_arr.shape}")
    try:
        meta = json.loads(str(meta_arr))
    except json.JSONDecodeError as exc:
        raise _bad(path, f"metadata is not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise _bad(path, "metadata must be a JSON object")
    if meta.get("format") != FORMAT:
        raise _bad(path, f"format {meta.get('format')!r} is not {FORMAT!r}")
    version = meta.get("format_version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise _bad(
            path, f"format_version {version!r} is not one of {list(READABLE_VERSIONS)} "
            "(the versions this flexmpc reads; a newer flexmpc wrote it?)"
        )
    if version >= 2:
        try:
            CommandRegion.from_dict(meta.get("region"))
        except InputError as exc:
            raise _bad(path, f"region: {exc}") from None
    lags = arrays["lags"]
    if lags.dtype.kind not in "iu" or lags.shape != (2,):
        raise _bad(path, f"lags must be 2 integers, got dtype {lags.dtype} shape {lags.shape}")
    n_y, n_u = int(lags[0]), int(lags[1])
    cfg_dict = meta.get("config")
    if not isinstance(cfg_dict, dict):
        raise _bad(path, "metadata has no config object")
    known = {f.name for f in dataclasses.fields(NarxConfig)}
    unknown = sorted(set(cfg_dict) - known)
    if unknown:
        raise _bad(path, f"unknown config key {unknown[0]!r}")
    try:
        config = NarxConfig(**cfg_dict)
    except (InputError, TypeError) as exc:
        raise _bad(path, f"invalid config ({exc})") from None
    if (config.n_y, config.n_u) != (n_y, n_u) or meta.get("n_y") != n_y or meta.get("n_u") != n_u:
        raise _bad(path, f"lags {[n_y, n_u]} disagree with the metadata")
    delay = meta.get("loop_delay_periods")
    if delay is not None and (isinstance(delay, bool) or not isinstance(delay, int)
                              or not 1 <= delay <= n_u):
        raise _bad(path, f"loop_delay_periods {delay!r} must be null or an integer from 1 to the "
                         f"input lags {n_u}")
    if version >= 4:
        _check_chain(meta, lambda why: _bad(path, why))
    else:
        meta.update(UNKNOWN_CHAIN)
    if meta.get("hidden") != config.hidden:
        raise _bad(path, f"hidden {meta.get('hidden')!r} disagrees with config {config.hidden}")
    hidden, n_in = config.hidden, config.n_in
    shapes = {
        "w1": (hidden, n_in), "b1": (hidden,), "w2": (2, hidden), "b2": (2,),
        "u_min": (2,), "u_max": (2,), "y_min": (2,), "y_max": (2,),
    }
    for key, shape in shapes.items():
        a = arrays[key]
        if a.dtype != np.float64:
            raise _bad(path, f"array {key!r} must be float64, got {a.dtype}")
        if a.shape != shape:
            raise _bad(path, f"array {key!r} must have shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise _bad(path, f"array {key!r} holds non-finite values")
    if meta.get("arrays_sha256") != arrays_sha256(arrays):
        raise _bad(path, "arrays_sha256 does not match the arrays (the file was altered)")
    try:
        scaler = MinMaxScaler.from_ranges(
            arrays["u_min"], arrays["u_max"], arrays["y_min"], arrays["y_max"]
        )
    except InputError as exc:
        raise _bad(path, str(exc)) from None
    if meta.get("scaling") != scaler.to_dict():
        raise _bad(path, "scaling in the metadata disagrees with the arrays")
    weights = (arrays["w1"], arrays["b1"], arrays["w2"], arrays["b2"])
    return NarxFile(config, weights, scaler, meta)


def _is_number(v: Any, low: float, high: float) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
            and low <= v <= high)


def _check_chain(meta: dict[str, Any], bad: Any) -> None:
    """Refuse chain entries of the wrong kind (``bad(why)`` builds the error)."""
    lag = meta.get("dominant_lag_s")
    if lag is not None and not (isinstance(lag, (list, tuple)) and len(lag) == 2
                                and all(_is_number(v, 0.0, 1e3) for v in lag)):
        raise bad(f"dominant_lag_s {lag!r} must be null or two numbers in [0, 1000] s")
    res = meta.get("dominant_lag_resolution_s")
    if res is not None and not _is_number(res, 0.0, 1e3):
        raise bad(f"dominant_lag_resolution_s {res!r} must be null or a number in [0, 1000] s")
    if (lag is None) != (res is None):
        raise bad("dominant_lag_s and dominant_lag_resolution_s must be both null or both set")
    source = meta.get("sensor_filter_source")
    if source not in SENSOR_FILTER_SOURCES:
        raise bad(f"sensor_filter_source {source!r} must be one of "
                  f"{list(SENSOR_FILTER_SOURCES)}")
    value = meta.get("sensor_filter_s")
    if source == "unknown":
        if value is not None:
            raise bad(f"sensor_filter_s {value!r} must be null when its source is unknown")
    elif not _is_number(value, 0.0, MAX_SENSOR_FILTER_S):
        raise bad(f"sensor_filter_s {value!r} must be a number in [0, {MAX_SENSOR_FILTER_S}] s "
                  f"(source {source!r})")
