"""The HMI process's view of the run: the recent trace, counts, loop figures, events, the lock.

Pure bookkeeping (no web): :class:`RunView` takes the records and events read from the rings and
answers what the page shows.  The web server (:mod:`flexmpc.hmi.server`) owns one.
"""

from __future__ import annotations

import hmac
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
        self._engaged_since: float | None = None  # wall time, s
        self._engaged_until: float | None = None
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
            engaged = bool(rec[_F["engaged"]] > 0)
            if engaged and not self._last_engaged:
                self._e2[:] = 0.0  # engaged again: the RMSE starts over
                self._n_eng = 0
                self._engaged_since, self._engaged_until = float(rec[_F["wall_time_s"]]), None
            elif self._last_engaged and not engaged:
                self._engaged_until = float(rec[_F["wall_time_s"]])
            if engaged:
                y = rec[[_F["force_inner_N"], _F["force_outer_N"]]]
                r = rec[[_F["ref_inner_N"], _F["ref_outer_N"]]]
                if np.all(np.isfinite(y)):
                    self._e2 += (y - r) ** 2
                    self._n_eng += 1
            self._last_engaged = engaged
            self.latest = rec

    def add_event(self, event: dict) -> bool:
        """Keep an event (a transition, an action's acknowledgement, a lock change).

        An event equal to one of the last two kept (the same kind, action, source, answer and
        detail; a request and its answer alternate; a transition only after the same transition)
        is not kept again: the kept one counts it
        in ``repeats`` and notes its ``last_wall_time``.  Repeated no-op requests (retract while
        DISARMED, many times a second) so add two records, not thousands.

        Returns
        -------
        bool
            Whether the event was kept as a new one.
        """
        event.setdefault("wall_time", time.time())
        key = _event_key(event)
        window = 1 if event.get("kind") == "transition" else 2
        for old in list(self.events)[-window:]:
            if _event_key(old) == key:
                old["repeats"] = int(old.get("repeats", 0)) + 1
                old["last_wall_time"] = event["wall_time"]
                return False
        self.events.append(event)
        return True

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

    def engagement(self) -> dict:
        """The RMSE's engagement: whether it goes on, its start and end (Unix time, s; ``None``
        while not known or not ended)."""
        return {"engaged": self._last_engaged, "since_wall_time": self._engaged_since,
                "until_wall_time": self._engaged_until, "periods": self._n_eng}

    def now(self) -> dict | None:
        """The latest period's values."""
        rec = self.latest
        if rec is None:
            return None
        out = {name: _clean(rec[i]) for i, name in enumerate(FIELDS)}
        out["wall_time_s"] = _clean(rec[_F["wall_time_s"]], 3)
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


_VOLATILE = frozenset({"id", "time_s", "wall_time", "last_wall_time", "repeats"})


def _event_key(event: dict) -> str:
    return json.dumps({k: v for k, v in event.items() if k not in _VOLATILE}, sort_keys=True,
                      default=str)


class ControlLock:
    """Which page may act (arm, disarm, set points); the others watch.

    The lock binds a page's secret (its SHA-256 digest, ``key``), never the page's public id:
    only the page that took it can act or release it.  It is a lease: it ends when its holder
    releases it or has not been seen (a request with its secret, or its open live channel) for
    ``lease_s``.  Retract needs no lock.

    Parameters
    ----------
    lease_s : float
        How long the holder may go unseen before the lock is free again, s.
    clock : callable, optional
        Monotonic time, s (default :func:`time.monotonic`; tests pass a simulated one).
    """

    def __init__(self, lease_s: float = 10.0, clock=time.monotonic) -> None:
        self.lease_s = float(lease_s)
        self.clock = clock
        self.holder: str | None = None  # the holder's public id (shown to every page)
        self.holder_source = ""
        self.since: float | None = None  # wall time
        self._key: str | None = None
        self._seen = 0.0

    def holds(self, key: str | None) -> bool:
        """Whether the page with digest ``key`` holds the lock (and renew its lease)."""
        self.expire()
        if key is None or self._key is None or not _same(key, self._key):
            return False
        self._seen = self.clock()
        return True

    def take(self, key: str, public_id: str, source: str) -> bool:
        """Take the lock for the page of digest ``key``; ``False`` when another holds it."""
        if self.holds(key):
            return True
        if self._key is not None:
            return False
        self._key, self.holder, self.holder_source = key, public_id, source
        self.since, self._seen = time.time(), self.clock()
        return True

    def seen(self, key: str) -> None:
        """The page of digest ``key`` is still there (its live channel is open)."""
        if self._key is not None and _same(key, self._key):
            self._seen = self.clock()

    def release(self, key: str | None) -> bool:
        """Release it if the page of digest ``key`` holds it."""
        if not self.holds(key):
            return False
        self._clear()
        return True

    def expire(self) -> str | None:
        """End the lease of a holder unseen for ``lease_s``; the source it named, else ``None``."""
        if self._key is None or self.clock() - self._seen <= self.lease_s:
            return None
        source = self.holder_source
        self._clear()
        return source

    def _clear(self) -> None:
        self._key = self.holder = self.since = None
        self.holder_source = ""

    def as_dict(self) -> dict:
        """What every page may know: the holder's public id and source, never its secret."""
        left = None if self._key is None else max(0.0, self.lease_s - (self.clock() - self._seen))
        return {"holder": self.holder, "source": self.holder_source, "since": self.since,
                "lease_s": self.lease_s, "lease_left_s": left}


def _same(a: str, b: str) -> bool:
    return hmac.compare_digest(a.encode(), b.encode())
