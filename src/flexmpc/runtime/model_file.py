"""Loading a model file for the runner: never a pickle, never a half-valid model.

:func:`load_model` first reads the ``.npz`` through :func:`flexmpc._io.load_npz` (a regular
file of at most :data:`~flexmpc._io.MAX_NPZ_BYTES`, each member's inflated size and each ``.npy``
header's declared size checked before anything of that size is allocated, never a pickle) and
checks every member (a member that needs a pickle, a corrupt archive or a non-finite weight is
refused there), then
hands the path to the model's own loader, :meth:`flexmpc.ident.NarxNet.load`, which checks the
format and the shapes.  Every failure is an :class:`~flexmpc.errors.InputError` naming the option.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from flexmpc import _io
from flexmpc.errors import InputError
from flexmpc.ident import NarxNet
from flexmpc.ident.chain import describe_chain
from flexmpc.ident.model_io import sniff_file_kind

__all__ = ["check_npz", "load_model", "model_chain"]

_ALLOWED_KINDS = frozenset("biufU")


def check_npz(path: str | Path, option: str = "--model") -> list[str]:
    """Open ``path`` as ``.npz`` without pickle and read every member.

    Parameters
    ----------
    path : str or Path
    option : str
        Named in error messages.

    Returns
    -------
    list of str
        The member names.

    Raises
    ------
    InputError
        Missing file, wrong suffix, not a zip archive, a member holding a pickle (object array),
        a member of another dtype than bool, integer, float or text, or a non-finite float.
    """
    p = _io.check_path(path, option)
    if p.suffix.lower() != ".npz":
        raise InputError(f"{option} {str(p)!r} must be a .npz model file")
    data = _io.read_bounded(p, max_bytes=_io.MAX_NPZ_BYTES, what=option)
    kind = sniff_file_kind(data[: 1 << 16])
    if kind == "pickle":
        raise InputError(f"{option} {str(p)!r} is a Python pickle; model files never hold pickles")
    if kind == "npy":
        raise InputError(f"{option} {str(p)!r} is a single array, not a .npz model archive")
    if kind != "zip":
        raise InputError(f"{option} {str(p)!r} is not a .npz (zip) archive"
                         + (" (it is empty)" if kind == "empty" else ""))
    arrays = _io.load_npz(p, what=option)
    names = list(arrays)
    for name, arr in arrays.items():
        _check_member(arr, name, p, option)
    if not names:
        raise InputError(f"{option} {str(p)!r} holds no arrays")
    return names


def _check_member(arr: np.ndarray, name: str, p: Path, option: str) -> None:
    if arr.dtype.kind not in _ALLOWED_KINDS:
        raise InputError(
            f"{option} {str(p)!r}: member {name!r} has dtype {arr.dtype}, allowed are bool, "
            "integer, float and text"
        )
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise InputError(f"{option} {str(p)!r}: member {name!r} holds NaN or inf")


def load_model(path: str | Path, option: str = "--model") -> Any:
    """The model in ``path``, checked (see the module docstring).

    Raises
    ------
    InputError
        See :func:`check_npz`; also any refusal of the model's loader.
    """
    check_npz(path, option)
    try:
        return NarxNet.load(path)
    except InputError as exc:
        raise InputError(f"{option} {str(path)!r}: {exc}") from None
    except (ValueError, KeyError, TypeError, OSError, zipfile.BadZipFile) as exc:
        raise InputError(f"{option} {str(path)!r} is not a valid model: {exc}") from None


def model_chain(net: Any) -> str | None:
    """The chain a loaded model's file records, in words (loop delay, dominant lag per end,
    sensor filter and its source; :func:`flexmpc.ident.chain.describe_chain`), or ``None`` for a
    model without file metadata."""
    meta = getattr(net, "metadata_", None)
    return describe_chain(meta) if isinstance(meta, dict) and meta else None
