"""The HMI process's view of the run: the recent trace, counts, loop figures, events, the lock.

Pure bookkeeping (no web): :class:`RunView` takes the records and events read from the rings and
answers what the page shows.  The web server (:mod:`flexmpc.hmi.server`) owns one.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque

import numpy as np

from flexmpc.hmi.protocol import FIELD, FIELDS, SOURCES, STATES, STATUSES

__all__ = ["RunView", "ControlLock"]

_F = FIELD


def _clean(v: float, digits: int = 4):
    return round(float(v), digits) if math.isfinite(v) else None


class RunView:
    """What the HMI knows about the run.

    Parameters
    ----------
    history_periods : int
        Records kept at full rate (the downloadable trace), periods.
    stats_periods : int
        Periods behind the p50/p99 figures.
    """

    def __init__(self, history_periods: int = 60_000, stats_periods: int = 2_000) -> None:
        self._hist = np.full((int(history_periods), len(FIELDS)), np.nan)
        self._n = 0  # records added in all
        self.stats_periods = int(stats_periods)
        self.status_counts = {s: 0 for s in STATUSES}
        self.source_counts = {s: 0 for s in SOURCES}
        self.missed = 0
        self.skipped = 0
        self.periods = 0
        self.lost = 0
        self._last_k = None
        self._e2 = np.zeros(2)
        self._n_eng = 0
        self._last_engaged = False
        self.events: deque[dict] = deque(maxlen=500)
        self.latest: np.ndarray | None = None

    # ------------------------------------------------------------------------------ intake
    def add_records(self, records: list[np.ndarray]) -> None:
        """Take period records (each shape (len(FIELDS),)), oldest first."""
        H = self._hist.shape[0]
        for rec in records:
            self._hist[self._n % H] = rec
            self._n += 1
            k = int(rec[_F["k"]])
            if self._last_k is not None and k > self._last_k + 1:
                self.skipped += k - self._last_k - 1
            self._last_k = k
            self.periods += 1
            self.missed += int(rec[_F["missed"]] > 0)
            st = int(rec[_F["status"]])
            if st >= 0:
                self.status_counts[STATUSES[min(st, len(STATUSES) - 1)]] += 1
            src = int(rec[_F["source"]])
            if 0 <= src < len(SOURCES):
                self.source_counts[SOURCES[src]] += 1
            engaged = rec[_F["engaged"]] > 0
            if engaged and not self._last_engaged:
                self._e2[:] = 0.0  # engaged again: the RMSE starts over
                self._n_eng = 0
            if engaged:
                y = rec[[_F["force_inner_N"], _F["force_outer_N"]]]
                r = rec[[_F["ref_inner_N"], _F["ref_outer_N"]]]
                if np.all(np.isfinite(y)):
                    self._e2 += (y - r) ** 2
                    self._n_eng += 1
            self._last_engaged = engaged
            self.latest = rec

    def add_event(self, event: dict) -> None:
        """Keep an event (a transition, an action's acknowledgement, a lock change)."""
        event.setdefault("wall_time", time.time())
        self.events.append(event)

    # ------------------------------------------------------------------------------ answers
    def recent(self, n: int) -> np.ndarray:
        """The last ``n`` records kept, oldest first, shape (m, len(FIELDS))."""
        H = self._hist.shape[0]
        m = min(n, self._n, H)
        idx = (np.arange(self._n - m, self._n)) % H
        return self._hist[idx]

    def rmse_N(self) -> list:
        """RMSE of each cell since the last engagement (the engaged periods), N."""
        if self._n_eng == 0:
            return [None, None]
        return [_clean(v) for v in np.sqrt(self._e2 / self._n_eng)]

    def now(self) -> dict | None:
        """The latest period's values."""
        rec = self.latest
        if rec is None:
            return None
        out = {name: _clean(rec[i]) for i, name in enumerate(FIELDS)}
        out["state"] = STATES[int(rec[_F["state"]])]
        out["source"] = SOURCES[int(rec[_F["source"]])] if rec[_F["source"]] >= 0 else "?"
        st = int(rec[_F["status"]])
        out["status"] = STATUSES[st] if 0 <= st < len(STATUSES) else "-"
        return out

    def loop_stats(self) -> dict:
        """p50/p99 of the period, compute and solve times over the recent periods; counts."""
        rec = self.recent(self.stats_periods)

        ran = rec[:, _F["status"]] >= 0  # the periods in which a controller ran

        def pct(col: str) -> dict:
            v = rec[:, _F[col]]
            if col == "solve_time_us":
                v = v[ran]
            v = v[np.isfinite(v)]
            if v.size == 0:
                return {"p50": None, "p99": None, "max": None}
            p50, p99 = np.percentile(v, [50, 99])
            return {"p50": _clean(p50, 3), "p99": _clean(p99, 3), "max": _clean(v.max(), 3)}

        total = self.periods + self.skipped
        return {
            "period_ms": pct("period_ms"), "compute_ms": pct("compute_ms"),
            "lateness_ms": pct("lateness_ms"), "solve_time_us": pct("solve_time_us"),
            "missed_deadlines": self.missed, "skipped_periods": self.skipped,
            "periods": self.periods,
            "missed_deadline_share": (self.missed + self.skipped) / total if total else 0.0,
            "telemetry_lost": self.lost, "window_periods": int(rec.shape[0]),
        }

    def trace_csv(self) -> str:
        """The kept trace as CSV text (header: the record's fields, codes as names)."""
        rec = self.recent(self._hist.shape[0])
        lines = [",".join(FIELDS)]
        for row in rec:
            vals = []
            for i, name in enumerate(FIELDS):
                v = row[i]
                if name == "state":
                    vals.append(STATES[int(v)])
                elif name == "source":
                    vals.append(SOURCES[int(v)] if v >= 0 else "")
                elif name == "status":
                    vals.append(STATUSES[int(v)] if v >= 0 else "")
                elif name == "k":
                    vals.append(str(int(v)))
                else:
                    vals.append("" if not math.isfinite(v) else repr(float(v)))
            lines.append(",".join(vals))
        return "\n".join(lines) + "\n"

    def events_jsonl(self) -> str:
        """The kept events, one JSON object a line."""
        return "".join(json.dumps(e, default=str) + "\n" for e in self.events)


class ControlLock:
    """Which browser may act (arm, disarm, set points); the others watch.

    Retract needs no lock.  The lock is released by its holder or when the holder's page goes.
    """

    def __init__(self) -> None:
        self.holder: str | None = None
        self.holder_source = ""
        self.since: float | None = None

    def take(self, client: str, source: str) -> bool:
        """Take the lock for ``client``; ``False`` when another holds it."""
        if self.holder not in (None, client):
            return False
        if self.holder != client:
            self.holder, self.holder_source, self.since = client, source, time.time()
        return True

    def release(self, client: str) -> bool:
        """Release it if ``client`` holds it."""
        if self.holder != client:
            return False
        self.holder, self.holder_source, self.since = None, "", None
        return True

    def as_dict(self) -> dict:
        return {"holder": self.holder, "source": self.holder_source, "since": self.since}
