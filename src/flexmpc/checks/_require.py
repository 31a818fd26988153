"""The failure of a conformance check: raised explicitly, so ``python -O`` checks as much."""

from __future__ import annotations

__all__ = ["ConformanceError", "require"]


class ConformanceError(AssertionError):
    """A plant, model or controller breaks a property its protocol asks for."""


def require(condition: object, message: str) -> None:
    """Raise :class:`ConformanceError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise ConformanceError(message)
