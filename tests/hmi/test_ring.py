"""The shared-memory ring between the loop and the HMI: never blocks, never tears, counts losses."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmpc.errors import InputError
from flexmpc.hmi.ring import SlotRing
from tests.conftest import examples


@pytest.fixture
def ring():
    r = SlotRing(8, 64)
    yield r
    r.close()
    r.unlink()


@settings(max_examples=examples(60), deadline=None)
@given(payloads=st.lists(st.binary(max_size=64), max_size=40), batch=st.integers(1, 9))
def test_reader_gets_the_latest_payloads_in_order_and_counts_the_rest(payloads, batch):
    w = SlotRing(8, 64)
    try:
        r = SlotRing(name=w.name)
        got = []
        for i in range(0, len(payloads), batch):
            for p in payloads[i : i + batch]:
                w.write_bytes(p)
            got.extend(r.read_bytes())
        # what was read is a subsequence in order; what was not is counted as lost
        assert len(got) + r.lost == len(payloads)
        it = iter(payloads)
        assert all(any(g == p for p in it) for g in got)
        if batch <= 8:
            assert r.lost == 0 and got == payloads
        r.close()
    finally:
        w.close()
        w.unlink()


def test_overrun_keeps_the_newest_slots(ring):
    r = SlotRing(name=ring.name)
    for i in range(20):
        ring.write_floats([i, 2.0 * i])
    recs = r.read_floats()
    assert [int(x[0]) for x in recs] == list(range(12, 20))
    assert r.lost == 12 and ring.consumed == 20
    assert r.read_floats() == []
    r.close()


def test_a_slot_overwritten_while_read_is_dropped_not_torn(ring):
    r = SlotRing(name=ring.name)
    ring.write_floats([1.0, 2.0])
    ring.write_floats([3.0, 4.0])
    ring._words[1, -1] = 99  # the writer is half-way through rewriting slot 1
    recs = r.read_floats()
    assert [list(x) for x in recs] == [[1.0, 2.0]] and r.lost == 1
    r.close()


def test_oversized_payload_and_bad_sizes_are_refused(ring):
    with pytest.raises(ValueError, match="exceeds"):
        ring.write_bytes(b"x" * 65)
    with pytest.raises(InputError, match="slots"):
        SlotRing(1, 64)
    with pytest.raises(InputError, match="multiple of 8"):
        SlotRing(4, 12)


def _write_in_child(name: str, n: int) -> None:
    w = SlotRing(name=name)
    for i in range(n):
        w.write_floats(np.full(4, float(i)))
    w.close_writer()
    w.close()


def test_another_process_writes_and_closes():
    ring = SlotRing(4096, 32)
    try:
        p = mp.get_context("spawn").Process(target=_write_in_child, args=(ring.name, 1000))
        p.start()
        p.join(60)
        assert p.exitcode == 0
        recs = ring.read_floats()
        assert len(recs) == 1000 and all(np.all(x == i) for i, x in enumerate(recs))
        assert ring.writer_closed
    finally:
        ring.close()
        ring.unlink()
