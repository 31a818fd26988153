"""Exceptions shared by every layer."""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad user input (an argument, a file, a value out of range).

    The message names the argument, the value and what is allowed; the command line turns it into
    exit status 2.
    """
