"""The client's period locked to the machine's tick: a function block.

A phase-locked read polls the machine until its measurement counter advances
(:class:`flexmpc.runtime.opcua_client.OpcUaMachine`). Each period it reports how many polls it
took and, when it had to wait, when the new measurement appeared. :meth:`PhaseLock.step` takes
that and returns how far to move the next wake-up, so the wake-up stays just after the machine's
tick and the command reaches the machine well before its next one (the loop delay stays fixed).

Two modes:

- **acquiring** (after the start or a jump): a read that found the new measurement at once moves
  the wake-up ``acquire_creep_s`` earlier, so a wake-up late in the machine's period comes back
  to its tick within a second;
- **tracking** (once a read that found it at once is followed by one that had to wait: the tick
  lies within the last creep step): it moves the wake-up ``lead_s`` plus that step past the
  boundary, then creeps ``track_creep_s`` per period. One read in ``lead_s / track_creep_s``
  periods (1,000 by default) then waits for the tick; the creep follows a relative clock drift of
  up to ``track_creep_s / period`` (100 ppm at 10 ms, beyond any crystal's tolerance).

A read that waited without a tick before it (two in a row) jumps by the measured wait: its
estimate is only as good as one poll's round trip, so the lock goes back to acquiring.
"""

from __future__ import annotations

from dataclasses import dataclass

from flexmpc.errors import InputError


@dataclass(frozen=True)
class PhaseLockSettings:
    """How the wake-up follows the machine's tick.

    Parameters
    ----------
    lead_s : float
        The wake-up's place after the tick, s (room for the wake-up's jitter). 1 ms.
    acquire_creep_s : float
        Creep per period while acquiring, s. 50 µs.
    track_creep_s : float
        Creep per period while tracking, s. 1 µs.
    max_jump_share : float
        A jump moves the wake-up at most this share of the period. 0.5.
    """

    lead_s: float = 1e-3
    acquire_creep_s: float = 5e-5
    track_creep_s: float = 1e-6
    max_jump_share: float = 0.5

    def __post_init__(self) -> None:
        for name in ("lead_s", "acquire_creep_s", "track_creep_s", "max_jump_share"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise InputError(f"PhaseLockSettings.{name} must be a positive number, got {v!r}")
        if self.track_creep_s > self.acquire_creep_s:
            raise InputError(
                f"PhaseLockSettings.track_creep_s ({self.track_creep_s!r}) must not exceed "
                f"acquire_creep_s ({self.acquire_creep_s!r})")


class PhaseLock:
    """Follow the machine's tick from each period's read (a function block).

    Parameters
    ----------
    period_s : float
        The control period, s.
    settings : PhaseLockSettings, optional
    """

    def __init__(self, period_s: float, settings: PhaseLockSettings | None = None) -> None:
        if not period_s > 0:
            raise InputError(f"period_s must be positive, got {period_s!r}")
        self.period_s = float(period_s)
        self.settings = settings or PhaseLockSettings()
        self.reset()

    def reset(self) -> None:
        """Back to acquiring (at the start and after a reconnect)."""
        self.tracking = False
        self._last_creep_s: float | None = None  # the last period's creep (None: it waited)
        #: Reads that waited for the tick, and those of them that jumped.
        self.waits = 0
        self.jumps = 0

    def start_offset_s(self, phase_s: float) -> float:
        """Where to put period 0 after a first read that waited ``phase_s`` for a tick, s
        after that read's start: one period after the tick, half the lead past it."""
        self.reset()
        return float(phase_s) + self.period_s + 0.5 * self.settings.lead_s

    def step(self, polls: int, phase_s: float | None) -> float:
        """One period's read in, the move of the next wake-up out.

        Parameters
        ----------
        polls : int
            Polls the read took (1: the new measurement was there at once).
        phase_s : float or None
            When it had to wait: from the read's start to the poll that found the new
            measurement, s; None when the first poll found it, or when none did (a stall).

        Returns
        -------
        float
            Move of the next wake-up, s (positive: later).
        """
        s = self.settings
        if phase_s is None:
            if polls > 1:  # waited and found nothing new: a stalled machine tells nothing
                self._last_creep_s = None
                return 0.0
            creep = s.track_creep_s if self.tracking else s.acquire_creep_s
            self._last_creep_s = creep
            return -creep
        self.waits += 1
        if self._last_creep_s is not None:  # the tick lies within the last creep step
            shift = self._last_creep_s + s.lead_s
            self.tracking = True
        else:
            shift = min(float(phase_s) + s.lead_s, s.max_jump_share * self.period_s)
            self.tracking = False
            self.jumps += 1
        self._last_creep_s = None
        return shift
