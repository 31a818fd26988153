"""The one range check of settings: numbers, integers and flags, each refused with a message that
names the setting, the value and what is allowed.

Used by the ``__post_init__`` of every frozen settings class (``PlantParams``, ``NarxConfig``,
``BenchConfig``, ``SupervisorConfig``).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

from flexmpc.errors import InputError

__all__ = ["check_number", "check_int", "check_bool"]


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
