"""The phase lock against a simulated machine tick and a simulated link (no wall clock).

The model: the machine ticks every ``T * (1 + drift)``; the client wakes at ``t0 + k T`` and polls
(each poll a round trip ``rtt``, the machine answering at its middle, plus jitter) until the
measurement counter advances; its command reaches the machine ``control + write`` after the read.
A period is late when the command misses the tick after the measurement's (the loop delay grows
by one period)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.conftest import examples

from flexmpc.errors import InputError
from flexmpc.runtime.opcua_client import POLL_GAP_S
from flexmpc.runtime.phase_lock import PhaseLock, PhaseLockSettings

T = 0.01


def _simulate(*, rtt_s: float, drift: float, phase0_s: float, periods: int, seed: int,
              jitter_s: float = 2e-4, control_s: float = 1.5e-3, settings=None):
    """Run the lock against the model; return per period (late, waited, offset of the
    machine's answer to the first poll after the tick, s)."""
    rng = np.random.default_rng(seed)
    Ts = T * (1.0 + drift)
    lock = PhaseLock(T, settings)

    def tick_before(t):  # index of the last tick at or before t
        return math.floor((t - phase0_s) / Ts)

    def poll(t_send):
        answer = t_send + 0.5 * rtt_s + abs(rng.normal(0.0, jitter_s))
        return tick_before(answer), answer - (phase0_s + tick_before(answer) * Ts), \
            t_send + rtt_s + abs(rng.normal(0.0, jitter_s))

    # period 0: the runner's acquisition (a read that waits for a tick)
    t = 0.0
    last, _, t = poll(t)
    while True:
        t_poll = t + POLL_GAP_S
        seen, _, t = poll(t_poll)
        if seen != last:
            t0 = t_poll + lock.start_offset_s(0.0)
            break
    late, waited, offset = [], [], []
    for k in range(periods):
        wake = t0 + k * T
        seen, off, t = poll(wake)
        polls, phase = 1, None
        while seen == last:
            t_poll = t + POLL_GAP_S
            seen, off, t = poll(t_poll)
            polls += 1
            phase = t_poll - wake
        arrival = t + control_s
        late.append(arrival > phase0_s + (seen + 1) * Ts)
        waited.append(polls > 1)
        offset.append(off)
        last = seen
        t0 += lock.step(polls, phase)
    return np.array(late), np.array(waited), np.array(offset), lock


@given(rtt_ms=st.floats(0.5, 4.0), drift_ppm=st.floats(-100.0, 100.0),
       phase0_ms=st.floats(0.0, 9.99), seed=st.integers(0, 2**16))
@settings(max_examples=examples(40), deadline=None)
def test_the_lock_keeps_the_commands_ahead_of_the_next_tick(rtt_ms, drift_ppm, phase0_ms, seed):
    """From any phase, for any round trip up to 4 ms and a clock drift up to 100 ppm: after the
    first second, at most one period in 1,000 misses its tick, and the machine answers the
    read between the tick and 2.5 ms after it."""
    late, waited, offset, lock = _simulate(rtt_s=rtt_ms * 1e-3, drift=drift_ppm * 1e-6,
                                           phase0_s=phase0_ms * 1e-3, periods=3000, seed=seed)
    after = slice(100, None)
    assert late[after].mean() <= 1e-3, (late[after].sum(), rtt_ms, drift_ppm)
    assert waited[after].mean() <= 2e-3
    assert np.percentile(offset[after], 99) <= 2.5e-3
    assert lock.tracking


def test_a_creep_without_the_boundary_search_waits_every_twentieth_period():
    """The tracking creep is what makes a wait rare: a lock that creeps as fast as it acquires
    waits for the tick about once per lead / creep = 20 periods."""
    fast = PhaseLockSettings(track_creep_s=5e-5)
    _, waited_fast, _, _ = _simulate(rtt_s=3e-3, drift=0.0, phase0_s=4e-3, periods=2000, seed=1,
                                     settings=fast)
    _, waited, _, _ = _simulate(rtt_s=3e-3, drift=0.0, phase0_s=4e-3, periods=2000, seed=1)
    assert waited_fast[100:].mean() > 0.03
    assert waited[100:].mean() < 0.002


def test_a_shifted_tick_is_found_again():
    """A wait with no creep before it (the tick moved, or a reconnect) jumps and acquires
    again."""
    lock = PhaseLock(T)
    assert lock.step(1, None) == pytest.approx(-5e-5)
    assert lock.step(2, 3e-4) == pytest.approx(5e-5 + 1e-3)  # the boundary: track
    assert lock.tracking
    assert lock.step(1, None) == pytest.approx(-1e-6)
    assert lock.step(3, 4e-3) == pytest.approx(1e-6 + 1e-3)
    assert lock.step(3, 4e-3) == pytest.approx(5e-3)  # two waits in a row: jump, capped
    assert not lock.tracking and lock.jumps == 1
    assert lock.step(4, None) == 0.0  # a stall tells nothing
    lock.reset()
    assert not lock.tracking and lock.waits == 0


@pytest.mark.parametrize("bad", [{"lead_s": 0.0}, {"track_creep_s": -1e-6},
                                 {"track_creep_s": 1e-4}, {"max_jump_share": "half"}])
def test_bad_settings_are_refused_by_name(bad):
    with pytest.raises(InputError, match=next(iter(bad))):
        PhaseLockSettings(**bad)
