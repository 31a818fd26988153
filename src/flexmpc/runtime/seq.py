"""Sequence numbers of the command link: 32-bit serial-number arithmetic (RFC 1982).

``CommandSeq`` and ``AppliedCommandSeq`` are UInt32 counters that wrap.  A command is newer than
another when its counter is ahead by less than half the range (``serial_ahead``); the machine
takes only newer commands, so a late or replayed one (50 after 100) is never applied, and a
reconnecting client goes on from the machine's counter.
"""

from __future__ import annotations

__all__ = ["SEQ_MODULUS", "next_seq", "serial_ahead", "serial_diff"]

#: The counters' range: UInt32.
SEQ_MODULUS = 2**32
_HALF = 2**31


def serial_diff(a: int, b: int) -> int:
    """``a - b`` in serial-number arithmetic: in ``[-2**31, 2**31)``.

    Examples
    --------
    >>> serial_diff(5, 2**32 - 3)
    8
    >>> serial_diff(50, 100)
    -50
    """
    d = (int(a) - int(b)) % SEQ_MODULUS
    return d - SEQ_MODULUS if d >= _HALF else d


def serial_ahead(a: int, b: int) -> bool:
    """Whether counter ``a`` is newer than ``b`` (RFC 1982: ahead by 1 to 2**31 - 1)."""
    return 0 < serial_diff(a, b) < _HALF


def next_seq(seq: int) -> int:
    """The counter after ``seq``, wrapping at 2**32."""
    return (int(seq) + 1) % SEQ_MODULUS
