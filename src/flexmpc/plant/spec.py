"""What a plant specification means, decided once: :func:`resolve_plant`.

Every entry point that takes a plant (``--plant`` of every command, the Gymnasium environment,
the HMI, the reproduction's tasks) resolves it here, so each accepts the same forms:

- ``None``: the default twin (the variant ``fast``);
- a variant name, one of :data:`~flexmpc.plant.params.PLANT_VARIANTS`;
- the path of a TOML file with a ``[plant]`` table (and an optional ``variant = "NAME"`` to
  start from), :meth:`~flexmpc.plant.params.PlantParams.from_toml`;
- a mapping of ``PlantParams`` keys over a variant (its optional key ``variant``; the form the
  reproduction's tasks carry to their workers), :func:`plant_mapping` writes it back;
- a :class:`~flexmpc.plant.params.PlantParams`, taken as it is.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flexmpc.errors import InputError
from flexmpc.plant.params import PLANT_VARIANTS, PlantParams, PlantParamsError, plant_variant

__all__ = ["PlantSpec", "resolve_plant", "plant_mapping", "plant_name"]

#: Every form a plant can be given in (see the module's docstring).
PlantSpec = PlantParams | str | Path | Mapping[str, Any] | None


def resolve_plant(spec: PlantSpec, *, option: str = "plant") -> PlantParams:
    """The plant parameters that ``spec`` names.

    Parameters
    ----------
    spec : PlantParams, str, Path, mapping or None
        See the module's docstring.
    option : str
        The argument's name in messages (``--plant`` on the command line).

    Raises
    ------
    InputError
        Naming ``option``, the value and what is allowed: an unknown variant, a path that is not
        a ``.toml`` file, an unreadable or malformed file, an unknown key or a value out of
        range.
    """
    param = None if option.startswith("-") else option
    try:
        if spec is None:
            return PlantParams()
        if isinstance(spec, PlantParams):
            return spec
        if isinstance(spec, Mapping):
            changes = dict(spec)
            base = plant_variant(changes.pop("variant", "fast"))
            return PlantParams.from_mapping({**base.to_dict(), **changes})
        if isinstance(spec, (str, Path)):
            text = str(spec)
            if text in PLANT_VARIANTS:  # a variant, also as a Path (typed options)
                return plant_variant(text)
            if not text.lower().endswith(".toml"):
                raise InputError(f"{option} {text!r} is neither a plant variant "
                                 f"({', '.join(PLANT_VARIANTS)}) nor a .toml file",
                                 param=param)
            return PlantParams.from_toml(spec)
    except PlantParamsError as exc:
        raise InputError(f"{option}: {exc}", param=param) from None
    raise InputError(f"{option} must be a plant variant ({', '.join(PLANT_VARIANTS)}), a .toml "
                     f"file, a mapping of plant parameters or PlantParams, got "
                     f"{type(spec).__name__}", param=param)


def plant_mapping(spec: PlantSpec, *, option: str = "plant") -> dict[str, Any] | None:
    """``spec`` as the mapping form of :func:`resolve_plant` (``None`` for the default twin),
    JSON-ready: a variant stays its name (``{"variant": name}``), anything else its full
    parameters."""
    if spec is None or str(spec) == "fast":
        return None
    if isinstance(spec, (str, Path)) and str(spec) in PLANT_VARIANTS:
        return {"variant": str(spec)}
    if isinstance(spec, Mapping):
        resolve_plant(spec, option=option)  # checked now, not on a worker
        return dict(spec)
    return resolve_plant(spec, option=option).to_dict()


def plant_name(spec: PlantSpec) -> str:
    """A short name of ``spec`` for captions and records: the variant's name, a TOML file's
    stem, or ``"custom"``."""
    if spec is None:
        return "fast"
    if isinstance(spec, (str, Path)):
        return str(spec) if str(spec) in PLANT_VARIANTS else Path(spec).stem
    if isinstance(spec, Mapping) and set(spec) <= {"variant"}:
        return str(spec.get("variant", "fast"))
    return "custom"
