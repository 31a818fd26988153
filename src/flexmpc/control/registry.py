"""Named controllers: what ``flexmpc simulate --controller NAME`` builds."""

from __future__ import annotations

from typing import Any

from flexmpc.control.constant import ConstantController
from flexmpc.errors import InputError

__all__ = ["CONTROLLER_NAMES", "make_controller"]

CONTROLLER_NAMES: tuple[str, ...] = ("constant",)


def make_controller(name: str, *, model: Any = None, config: dict | None = None, **options: Any):
    """Build the controller called ``name``.

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    model : NarxNet, optional
        The identified model (needed by the model-based controllers).
    config : dict, optional
        Settings from ``--config C.toml`` (its ``[controller]`` table).
    **options
        ``u_V`` for ``constant``.
    """
    if name == "constant":
        u_V = options.get("u_V")
        if u_V is None:
            raise InputError("--controller constant needs --u-V INNER OUTER")
        return ConstantController(u_V)
    raise InputError(f"--controller {name!r} is not one of {', '.join(CONTROLLER_NAMES)}")
