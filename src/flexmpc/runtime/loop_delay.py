"""The loop delay, measured every period from the command counters.

Loop delay ``d``: the first reading that shows command ``k`` is reading ``k + d`` (the fast
twin: 1; the calibrated twin: 2; docs/runtime.md).  A machine reports with each reading the
counter of the command that reading shows (``AppliedCommandSeq``; the twin in simulation
likewise) beside the counter of the last command sent (``command_seq``); the runner sends one
command per period, so ``d = command_seq - applied_command_seq + 1``
(:func:`measured_delay`).

:class:`LoopDelayWatch` establishes the loop's delay from the run's first measured periods
(refusing a loop whose delay is not the one the controller's model was identified at), keeps the
run's histogram and a window of the last periods: more than ``max_off`` of the last ``window``
periods off the design delay is a fault, named with the delays seen.  It is a function block: :meth:`LoopDelayWatch.update` takes one period's delay
and returns the fault's cause (``""`` when none).
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass

from flexmpc._validate import check_int
from flexmpc.runtime.seq import serial_diff

__all__ = ["LoopDelayWatch", "LoopDelayWindow", "measured_delay", "mode_delay"]


def measured_delay(extras: dict) -> int | None:
    """The loop delay of this period's reading, periods, from a machine's extras.

    Parameters
    ----------
    extras : dict
        What the machine reported with the reading: ``command_seq`` (the last command sent)
        and ``applied_command_seq`` (the command the reading shows; 0 for none yet).

    Returns
    -------
    int or None
        ``None`` where the machine does not report the counters, or shows no command yet.
    """
    sent, applied = extras.get("command_seq"), extras.get("applied_command_seq")
    if sent is None or applied is None or int(applied) == 0:
        return None
    return serial_diff(int(sent), int(applied)) + 1


def mode_delay(delays) -> int | None:
    """The most frequent measured delay (the smaller on a tie); ``None`` when none measured."""
    seen = Counter(d for d in delays if d is not None)
    if not seen:
        return None
    return min(seen, key=lambda d: (-seen[d], d))


@dataclass(frozen=True)
class LoopDelayWindow:
    """The rule on the loop delay.

    Attributes
    ----------
    window : int
        Periods the rule looks back over (100: 1 s at 10 ms).
    max_off : int
        Periods of the window that may be off the design delay (10); one more is a fault.
    """

    window: int = 100
    max_off: int = 10

    def __post_init__(self) -> None:
        check_int("window", self.window, 1)
        check_int("max_off", self.max_off, 0, self.window - 1)


class LoopDelayWatch:
    """The run's loop delays: the design delay, a histogram of every period and the fault rule
    on a window.

    The first ``establish_periods`` measured periods establish the loop's delay (their most
    frequent value): where the controller's design delay is known (its model's) and differs,
    that is a mismatch (:attr:`mismatch`, the cause: the run is refused); where it is not known,
    the established delay becomes the design delay.  From then on the window rule applies.

    Parameters
    ----------
    expected_periods : int or None
        The delay the controller was designed for (the model's ``loop_delay_periods``);
        ``None``: the delay the loop shows at its start.
    rule : LoopDelayWindow, optional
    establish_periods : int
        Measured periods that establish the loop's delay (5).
    """

    def __init__(self, expected_periods: int | None = None, rule: LoopDelayWindow | None = None,
                 *, establish_periods: int = 5) -> None:
        if expected_periods is not None:
            check_int("expected_periods", expected_periods, 1)
        check_int("establish_periods", establish_periods, 1)
        self.rule = rule or LoopDelayWindow()
        self.expected_periods = expected_periods
        self.establish_periods = int(establish_periods)
        self.design_periods: int | None = None
        self.source = ""
        self.mismatch = ""
        self.histogram: Counter = Counter()
        self._first: list[int] = []
        self._window: deque[bool] = deque(maxlen=self.rule.window)
        self._off = 0
        self.last_periods: int | None = None

    def expect(self, expected_periods: int | None) -> None:
        """Set the delay the controller was designed for, before the run starts."""
        if expected_periods is not None:
            check_int("expected_periods", expected_periods, 1)
        self.expected_periods = expected_periods

    def clear_window(self) -> None:
        """Forget the window (after the fault was acted on, or a reconnect); the histogram
        and the design delay stay."""
        self._window.clear()
        self._off = 0

    def update(self, delay_periods: int | None) -> str:
        """Count one period's measured delay; the cause of a fault or a mismatch, or ``""``.

        Once the design delay is set, a period whose delay is unknown (``None``) counts as off
        it: a machine that stops reporting its counters is not trusted to be on time.
        """
        self.last_periods = delay_periods
        self.histogram["unknown" if delay_periods is None else int(delay_periods)] += 1
        if self.mismatch:
            return ""
        if self.design_periods is None:
            if delay_periods is None:
                return ""
            self._first.append(int(delay_periods))
            if len(self._first) < self.establish_periods:
                return ""
            seen = mode_delay(self._first)
            if self.expected_periods is not None and seen != self.expected_periods:
                self.mismatch = (
                    f"the loop's measured delay is {seen} period(s) (its first "
                    f"{len(self._first)} measured periods: {self._first}), but the controller "
                    f"was designed for {self.expected_periods} (the model's loop_delay_periods): "
                    "identify the model on this loop (identify --machine), or give the twin the "
                    "same delay"
                )
                return self.mismatch
            self.design_periods = seen if self.expected_periods is None else self.expected_periods
            self.source = "controller" if self.expected_periods is not None else \
                "measured at start"
            return ""
        off = delay_periods != self.design_periods
        if len(self._window) == self._window.maxlen and self._window[0]:
            self._off -= 1
        self._window.append(off)
        self._off += off
        if self._off > self.rule.max_off:
            return (
                f"loop delay: {self._off} of the last {len(self._window)} periods off the design "
                f"delay of {self.design_periods} period(s) (this period: "
                f"{'unknown' if delay_periods is None else delay_periods})"
            )
        return ""

    def summary(self) -> dict:
        """``design_periods``, ``design_source`` (``controller``: the model's; ``measured at
        start``; ``not measured``), ``expected_periods``, ``mismatch`` (the cause, or ``""``),
        ``histogram`` (delay -> periods, ``unknown`` for unmeasured), ``share_at_design``."""
        ints = sorted(k for k in self.histogram if k != "unknown")
        hist = {str(k): self.histogram[k] for k in ints}
        if "unknown" in self.histogram:
            hist["unknown"] = self.histogram["unknown"]
        total = sum(self.histogram.values())
        at = self.histogram.get(self.design_periods, 0) if self.design_periods is not None else 0
        return {"design_periods": self.design_periods,
                "design_source": self.source or "not measured",
                "expected_periods": self.expected_periods, "mismatch": self.mismatch,
                "histogram": hist,
                "share_at_design": (at / total) if total and self.design_periods else None}
