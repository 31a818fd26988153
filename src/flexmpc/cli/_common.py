"""The loaders of the command modules, in one place: input files, the twin, models, references.

Each input file is read through :func:`flexmpc._io.read_bounded` (it exists, is a regular file --
a FIFO or device is refused without blocking --, and is not larger than the cap of its kind, a
constant of :mod:`flexmpc._io`); each output path is checked before any work (suffix, a writable
directory, not the same file as an input).  Every path of every file option passes
:func:`flexmpc._io.check_path` (length and name limits) first.  Every refusal is an
:class:`~flexmpc.errors.InputError` naming the option.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flexmpc import _io
from flexmpc._io import check_distinct, check_path, check_writable
from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin, PlantParams
from flexmpc.plant.spec import resolve_plant

__all__ = [
    "check_input_file",
    "check_path_options",
    "check_new_output",
    "check_output_path",
    "check_outputs",
    "load_controller_config",
    "load_model",
    "load_plant_params",
    "load_reference",
    "reference_file",
    "make_twin",
    "reachable_force_N",
]

def check_path_options(params: Any, values: dict[str, Any]) -> None:
    """Run :func:`flexmpc._io.check_path` on every path a command's options hold, before the
    command runs (a 5000-character path is refused with its option named, whether or not the
    command would open it).

    Parameters
    ----------
    params : iterable of click parameters
        The command's parameters (``name``: the Python name, ``opts``: its flags).
    values : dict
        Python name -> value, as the command is called.
    """
    flags = {p.name: p.opts[0] for p in params if getattr(p, "opts", None)}
    for name, value in values.items():
        for v in value if isinstance(value, (list, tuple)) else (value,):
            if isinstance(v, Path):
                check_path(v, flags.get(name, name))


def check_input_file(path: Path, option: str, max_bytes: int) -> Path:
    """Refuse a missing, non-regular, oversized or unreadable input file (it is read, within
    ``max_bytes``, by :func:`flexmpc._io.read_bounded`; the loader reads it again the same way)."""
    p = check_path(path, option)
    _io.read_bounded(p, max_bytes=max_bytes, what=option)
    return p


def _read_toml(path: Path, option: str) -> dict:
    import tomllib

    text = _io.read_text_bounded(path, max_bytes=_io.MAX_TOML_BYTES, what=option, kind="TOML")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{option} {str(path)!r} is not valid TOML: {exc}") from None


def load_plant_params(path: Path | str | None) -> PlantParams:
    """The plant parameters of ``--plant``: a variant name (``fast``, ``calibrated``), a TOML
    file, or the defaults (``fast``) if ``None`` (:func:`flexmpc.plant.spec.resolve_plant`)."""
    return resolve_plant(path, option="--plant")


def make_twin(path: Path | str | None, seed: int = 0) -> FlexurePrinterTwin:
    """A twin with the parameters of ``--plant`` and the noise of ``--seed``."""
    from flexmpc.cli._options import SEED_MAX

    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed <= SEED_MAX:
        raise InputError(f"--seed {seed!r} must be an integer in [0, {SEED_MAX}]")
    params = load_plant_params(path)
    try:
        return FlexurePrinterTwin(params, seed=seed)
    except (ValueError, RuntimeError) as exc:  # e.g. a static equilibrium that does not exist
        raise InputError(f"--plant {str(path)!r}: the twin cannot be built: {exc}") from None


def reachable_force_N(twin: FlexurePrinterTwin) -> np.ndarray:
    """The contact force at each end under the largest command, at rest, N, shape (2,).

    The twin is reset afterwards (the run that follows resets it again with its own seed).
    """
    try:
        twin.reset(seed=0, u0_V=np.asarray(twin.input_limits_V, dtype=float)[:, 1])
        force = np.asarray(twin.true_contact_force_N, dtype=float)
    except (ValueError, RuntimeError) as exc:
        raise InputError(f"--plant: no rest state at the largest command ({exc})") from None
    finally:
        try:
            twin.reset(seed=0)
        except (ValueError, RuntimeError):
            pass
    return np.maximum(force, 0.0)


def load_controller_config(path: Path | None) -> dict:
    """The ``[controller]`` table of ``--config C.toml`` (empty if ``None``)."""
    if path is None:
        return {}
    data = _read_toml(path, "--config")
    unknown = sorted(set(data) - {"controller"})
    if unknown:
        raise InputError(f"--config {str(path)!r}: unknown table(s) {', '.join(unknown)}; "
                         "only [controller] is read")
    table = data.get("controller", {})
    if not isinstance(table, dict):
        raise InputError(f"--config {str(path)!r}: [controller] must be a table")
    return table


def load_model(path: Path | None, option: str = "--model") -> Any:
    """The model of ``--model M.npz`` (``None`` if not given), checked and never unpickled."""
    if path is None:
        return None
    from flexmpc.runtime.model_file import load_model as _load

    return _load(path, option)


def reference_file(name: str) -> Path | None:
    """The CSV profile ``--reference`` names, or ``None`` for a built-in reference."""
    return Path(name) if name.lower().endswith(".csv") else None


def load_reference(name: str, level_N: float, max_force_N) -> Any:
    """The reference of ``--reference`` (a name or a CSV profile), its forces within reach."""
    from flexmpc.sim import make_reference

    profile = reference_file(name)
    if profile is not None:
        check_path(profile, "--reference")
    try:
        return make_reference(name, level_N=level_N, max_force_N=max_force_N)
    except InputError as exc:
        if profile is None:
            raise
        raise InputError(f"--reference: {exc}") from None


def check_output_path(path: Path | None, option: str, suffixes: tuple[str, ...]) -> None:
    """Refuse an output path with the wrong suffix or in a directory that cannot be written."""
    if path is None:
        return
    path = check_path(path, option)
    if path.suffix.lower() not in suffixes:
        raise InputError(f"{option} {str(path)!r} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise InputError(f"{option} {str(path)!r} is a directory, not a file")
    check_writable(path, option)


def check_new_output(path: Path | None, option: str, suffixes: tuple[str, ...]) -> None:
    """Refuse, before any work, an output that must be a new file: one whose path exists (a file,
    a directory, a link) or whose directory does not, besides what :func:`check_output_path`
    refuses.  The file is then written with ``exclusive`` (:class:`flexmpc._io.AtomicFile`), so
    one that appears meanwhile is not replaced either."""
    if path is None:
        return
    check_output_path(path, option, suffixes)
    if path.exists() or path.is_symlink():
        raise InputError(f"{option} {str(path)!r} exists; it is not overwritten (name a new file)")
    parent = path.parent
    if not parent.is_dir():
        raise InputError(f"{option} {str(path)!r}: the directory {str(parent)!r} does not exist")


def check_outputs(inputs: dict[str, Any], outputs: dict[str, tuple[Path | None, tuple[str, ...]]]
                  ) -> None:
    """Check each output (suffix, writable) and that none of them names an input or another.

    Parameters
    ----------
    inputs : dict
        Option -> path of the inputs (``None`` skipped).
    outputs : dict
        Option -> (path or ``None``, allowed suffixes).
    """
    for option, (path, suffixes) in outputs.items():
        check_output_path(path, option, suffixes)
    check_distinct(inputs, {k: v[0] for k, v in outputs.items()})
