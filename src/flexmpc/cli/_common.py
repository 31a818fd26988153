"""Helpers shared by the command modules: loading a plant, writing results."""

from __future__ import annotations

from pathlib import Path

from flexmpc.errors import InputError
from flexmpc.plant import FlexurePrinterTwin, PlantParams, PlantParamsError

__all__ = ["load_plant_params", "make_twin", "check_output_path"]


def load_plant_params(path: Path | None) -> PlantParams:
    """The plant parameters of ``--plant P.toml`` (defaults if ``None``)."""
    if path is None:
        return PlantParams()
    try:
        return PlantParams.from_toml(path)
    except PlantParamsError as exc:
        raise InputError(f"--plant: {exc}") from None


def make_twin(path: Path | None, seed: int = 0) -> FlexurePrinterTwin:
    """A twin with the parameters of ``--plant``."""
    return FlexurePrinterTwin(load_plant_params(path), seed=seed)


def check_output_path(path: Path | None, option: str, suffixes: tuple[str, ...]) -> None:
    """Refuse an output path with the wrong suffix or in a missing directory, before any work."""
    if path is None:
        return
    if path.suffix.lower() not in suffixes:
        raise InputError(f"{option} {str(path)!r} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise InputError(f"{option} {str(path)!r} is a directory, not a file")
