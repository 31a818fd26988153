"""Exceptions shared by every layer."""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad user input (an argument, a file, a value out of range).

    The message names the argument, the value and what is allowed; the command line turns it into
    exit status 2.  The library names its own parameters (``u_V``, ``model``, ``duration_s``);
    ``param`` says which one, so the command line can name its option (``--u-V``) instead.

    Parameters
    ----------
    message : str
    param : str or tuple of str, optional
        The library parameter(s) the message is about, as written in the message.
    """

    def __init__(self, message: str = "", *, param: str | tuple[str, ...] | None = None) -> None:
        super().__init__(message)
        self.param = param
