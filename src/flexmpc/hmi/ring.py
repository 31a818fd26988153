"""A bounded single-writer ring of fixed-size slots in shared memory, between two processes.

The writer never waits: it overwrites the oldest slot.  Each slot carries its sequence number
before and after the payload; a reader copies the slot and keeps it only when both numbers are
the one it expects, so a slot overwritten while it was being read is dropped, never torn.  The
reader counts what it lost.  No pickling: payloads are raw bytes (float64 records, UTF-8 JSON).

Layout (little-endian uint64 words): header ``[written, consumed, flags, slots, payload_bytes]``
then ``slots`` slots of ``[seq_begin, length, payload..., seq_end]``.
"""

from __future__ import annotations

from multiprocessing import shared_memory

import numpy as np

from flexmpc.errors import InputError

__all__ = ["SlotRing", "FLAG_CLOSED"]

_HEADER_WORDS = 5
#: ``flags`` bit set by the writer when it will write no more.
FLAG_CLOSED = 1


class SlotRing:
    """A ring of ``slots`` slots of at most ``payload_bytes`` each, in shared memory.

    Parameters
    ----------
    slots : int
        Number of slots (the reader may lag this many writes behind before it loses any).
    payload_bytes : int
        Largest payload, bytes (a multiple of 8).
    name : str, optional
        Attach to the existing ring of this name (the other process) instead of creating one.

    Notes
    -----
    One writer and one reader, each in one thread.  The creator owns the memory: it calls
    :meth:`unlink` when done; the other side only :meth:`close`.
    """

    def __init__(self, slots: int = 0, payload_bytes: int = 0, *, name: str | None = None) -> None:
        if name is None:
            if slots < 2 or payload_bytes < 8 or payload_bytes % 8:
                raise InputError(
                    f"a ring needs slots >= 2 and payload_bytes a positive multiple of 8, got "
                    f"{slots!r}, {payload_bytes!r}"
                )
            words = _HEADER_WORDS + slots * (3 + payload_bytes // 8)
            self._shm = shared_memory.SharedMemory(create=True, size=8 * words)
            self._owner = True
            head = np.ndarray((_HEADER_WORDS,), dtype="<u8", buffer=self._shm.buf)
            head[:] = (0, 0, 0, slots, payload_bytes)
        else:
            self._shm = shared_memory.SharedMemory(name=name)
            self._owner = False
            head = np.ndarray((_HEADER_WORDS,), dtype="<u8", buffer=self._shm.buf)
            slots, payload_bytes = int(head[3]), int(head[4])
        self.slots = int(slots)
        self.payload_bytes = int(payload_bytes)
        self._head = head
        self._w = 3 + self.payload_bytes // 8
        self._words = np.ndarray(
            (self.slots, self._w), dtype="<u8", buffer=self._shm.buf, offset=8 * _HEADER_WORDS
        )
        self._bytes = np.ndarray(
            (self.slots, 8 * self._w), dtype=np.uint8, buffer=self._shm.buf, offset=8 * _HEADER_WORDS
        )
        self._floats = self._words.view("<f8")
        self.read_count = 0  # reader side: next sequence number to read
        self.lost = 0  # reader side: slots overwritten before they were read

    @property
    def name(self) -> str:
        """Name to attach with from another process."""
        return self._shm.name

    # ------------------------------------------------------------------------------- writer
    @property
    def written(self) -> int:
        """Payloads written so far."""
        return int(self._head[0])

    def write_bytes(self, payload: bytes) -> None:
        """Write one payload (never blocks; overwrites the oldest slot)."""
        n = len(payload)
        if n > self.payload_bytes:
            raise ValueError(f"payload of {n} bytes exceeds the slot's {self.payload_bytes}")
        seq = int(self._head[0])
        s = seq % self.slots
        row = self._words[s]
        row[0] = seq + 1  # seq_begin: "being written as seq"
        row[1] = n
        self._bytes[s, 16 : 16 + n] = np.frombuffer(payload, dtype=np.uint8)
        row[-1] = seq + 1
        self._head[0] = seq + 1

    def write_floats(self, values) -> None:
        """Write one record of float64 values (at most ``payload_bytes / 8`` of them)."""
        v = np.asarray(values, dtype="<f8")
        n = v.size
        seq = int(self._head[0])
        s = seq % self.slots
        row = self._words[s]
        row[0] = seq + 1
        row[1] = 8 * n
        self._floats[s, 2 : 2 + n] = v
        row[-1] = seq + 1
        self._head[0] = seq + 1

    def close_writer(self) -> None:
        """Tell the reader that no more payloads come."""
        self._head[2] = int(self._head[2]) | FLAG_CLOSED

    @property
    def writer_closed(self) -> bool:
        """Whether the writer said it writes no more."""
        return bool(int(self._head[2]) & FLAG_CLOSED)

    @property
    def consumed(self) -> int:
        """Payloads the reader has taken (it publishes this; a writer may use it as back-pressure)."""
        return int(self._head[1])

    # ------------------------------------------------------------------------------- reader
    def _read(self, limit: int | None, as_floats: bool) -> list:
        written = int(self._head[0])
        start = max(self.read_count, written - self.slots)
        self.lost += start - self.read_count
        if limit is not None:
            written = min(written, start + limit)
        out = []
        for seq in range(start, written):
            s = seq % self.slots
            row = self._words[s].copy()
            n = int(row[1])
            if int(row[0]) != seq + 1 or int(row[-1]) != seq + 1 or n > self.payload_bytes:
                self.lost += 1  # overwritten while read
                continue
            if as_floats:
                out.append(row[2 : 2 + n // 8].view("<f8"))
            else:
                out.append(row[2:-1].view(np.uint8)[:n].tobytes())
        self.read_count = written
        self._head[1] = written
        return out

    def read_bytes(self, limit: int | None = None) -> list[bytes]:
        """The payloads written since the last read (oldest first, at most ``limit``)."""
        return self._read(limit, as_floats=False)

    def read_floats(self, limit: int | None = None) -> list[np.ndarray]:
        """The float records written since the last read (oldest first, at most ``limit``)."""
        return self._read(limit, as_floats=True)

    # ------------------------------------------------------------------------------ cleanup
    def close(self) -> None:
        """Detach from the memory."""
        self._head = self._words = self._bytes = self._floats = None  # drop buffer exports
        try:
            self._shm.close()
        except BufferError:  # a view still lives somewhere; the OS frees it at exit
            pass

    def unlink(self) -> None:
        """Free the memory (the creator, once both sides are done)."""
        if self._owner:
            try:
                self._shm.unlink()
            except FileNotFoundError:
                pass
