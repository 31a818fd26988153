"""The one range check of settings: numbers, integers and flags, each refused with a message that
names the setting, the value and what is allowed.

Used by the ``__post_init__`` of every frozen settings class (``PlantParams``, ``NarxConfig``,
``BenchConfig``, ``SupervisorConfig``, ``NNMPCConfig``, ``PIDConfig``, ``EngagementConfig``,
``TareLimits``), and :func:`replace_from_mapping` by their ``from_mapping``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np

from flexmpc.errors import InputError

__all__ = ["check_number", "check_int", "check_bool", "check_limit_pairs", "replace_from_mapping"]

_Settings = TypeVar("_Settings")


def _allowed(low: float, high: float, low_open: bool, high_open: bool) -> str:
    if math.isinf(high) and math.isinf(low):
        return "finite"
    if math.isinf(high):
        return f"{'>' if low_open else '>='} {low}"
    if math.isinf(low):
        return f"{'<' if high_open else '<='} {high}"
    return f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"


def check_number(
    name: str,
    value: Any,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
    label: str | None = None,
    error: type[Exception] = InputError,
) -> float:
    """``value`` as a float if it is a finite real number (not a bool) within the bounds.

    Parameters
    ----------
    name : str
        The setting, for the message.
    value : object
    low, high : float
        Bounds (infinite: none); ``low_open``/``high_open`` exclude them.
    label : str, optional
        How the message names the setting (default ``name``).
    error : exception class
        Raised on a refusal (default :class:`~flexmpc.errors.InputError`).

    Returns
    -------
    float

    Raises
    ------
    error
        ``"<label> must be a number <allowed>, got <value>"``.
    """
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok:
        v = float(value)
        ok = (math.isfinite(v) and (v > low if low_open else v >= low)
              and (v < high if high_open else v <= high))
    if not ok:
        raise error(f"{label or name} must be a number {_allowed(low, high, low_open, high_open)}, "
                    f"got {value!r}")
    return v


def check_int(
    name: str,
    value: Any,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    label: str | None = None,
    error: type[Exception] = InputError,
) -> int:
    """``value`` as an int if it is an integer (a numpy one too, not a bool) in ``[low, high]``.

    Returns
    -------
    int

    Raises
    ------
    error
        ``"<label> must be an integer <allowed>, got <value>"``.
    """
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool) and low <= value <= high
    if not ok:
        raise error(f"{label or name} must be an integer {_allowed(low, high, False, False)}, "
                    f"got {value!r}")
    return int(value)


def check_bool(name: str, value: Any, *, label: str | None = None,
               error: type[Exception] = InputError) -> bool:
    """``value`` if it is ``True`` or ``False``.

    Returns
    -------
    bool

    Raises
    ------
    error
        ``"<label> must be true or false, got <value>"``.
    """
    if not isinstance(value, bool):
        raise error(f"{label or name} must be true or false, got {value!r}")
    return value


def check_limit_pairs(name: str, value: Any, *, error: type[Exception] = InputError
                      ) -> tuple[tuple[float, float], tuple[float, float]]:
    """``value`` as two ``(low, high)`` pairs of finite floats with ``low < high`` (a box of the
    two commands, e.g. ``input_limits_V``).

    Returns
    -------
    tuple of two (float, float)
        Shape (2, 2): row ``c`` is ``(low, high)`` of channel ``c``.

    Raises
    ------
    error
        ``"<name> must be two (low, high) pairs with low < high, got <value>"``.
    """
    try:
        lim = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        lim = np.zeros(0)
    if lim.shape != (2, 2) or not np.all(np.isfinite(lim)) or np.any(lim[:, 0] >= lim[:, 1]):
        raise error(f"{name} must be two (low, high) pairs with low < high, got {value!r}")
    return tuple(map(tuple, lim.tolist()))


def replace_from_mapping(cls: type[_Settings], values: Mapping[str, Any],
                         base: _Settings | None = None, *, what: str) -> _Settings:
    """``base`` (default ``cls()``) with the settings of ``values`` (a TOML table) replaced.

    Parameters
    ----------
    cls : dataclass type
    values : mapping of str to object
        Setting names (fields of ``cls``) to values.
    base : cls, optional
    what : str
        What the settings are, for the message (``"controller"``, ``"PID"``).

    Raises
    ------
    InputError
        ``"unknown <what> setting(s) <names>; allowed: <fields>"`` for a key that is not a
        field; the checks of ``cls`` for the values.
    """
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise InputError(
            f"unknown {what} setting(s) {', '.join(unknown)}; allowed: {', '.join(sorted(names))}"
        )
    return dataclasses.replace(base or cls(), **values)
