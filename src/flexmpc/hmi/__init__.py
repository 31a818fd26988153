"""The operator's screen: a live web HMI for a running controller.

The loop's process publishes through :class:`~flexmpc.hmi.link.HmiLink` (shared-memory rings,
never blocking); the page is served by :mod:`flexmpc.hmi.server` (aiohttp, WebSocket, uPlot) in
its own process (:mod:`flexmpc.hmi.process`).  See ``docs/hmi.md``.
"""

from __future__ import annotations

from flexmpc.hmi.options import HmiOptions

__all__ = ["HmiOptions"]
