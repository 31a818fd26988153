"""A supervised loop on the twin in simulated time, paced to the wall clock for a page to watch,
with faults the test switches on when it wants them: a forced DEGRADED, SAFE or tracking loss.

The supervisor, the engagement, the HMI link and the server are the real ones; the clock is a
:class:`~flexmpc.runtime.timing.SimulatedClock` (the supervisor's deadlines and the controller's
timing never depend on the test machine's load) that also waits for each deadline on the wall
clock, so the page sees a run at about real time.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from flexmpc.control.registry import make_controller
from flexmpc.hmi.link import HmiLink
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime import (
    InlineCall,
    Runner,
    SimulatedClock,
    SimulatedMachine,
    Supervisor,
    SupervisorConfig,
)
from flexmpc.runtime.engagement import EngagementConfig
from flexmpc.runtime.machine import MachineWrapper
from flexmpc.sim import ConstantReference
from tests.hmi._inproc import InProc


class PacedClock(SimulatedClock):
    """Simulated time whose deadlines are also waited for on the wall clock."""

    def __init__(self) -> None:
        super().__init__()
        self._wall0: float | None = None

    def sleep_until(self, deadline_s: float) -> None:
        super().sleep_until(deadline_s)
        if self._wall0 is None:
            self._wall0 = time.monotonic() - deadline_s
        delay = self._wall0 + deadline_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)


class SwitchMachine(MachineWrapper):
    """The twin, whose readings the test turns to NaN for ``nan_periods`` periods."""

    def __init__(self, machine) -> None:
        super().__init__(machine)
        self.nan_periods = 0
        self.mode = getattr(machine, "mode", "")

    def read(self):
        y, seq = self.machine.read()
        if self.nan_periods > 0:
            self.nan_periods -= 1
            return np.full(2, np.nan), seq
        return y, seq


class SwitchController:
    """A controller whose command the test offsets when it wants a tracking loss."""

    def __init__(self, controller) -> None:
        self.controller = controller
        self.offset_V = np.zeros(2)

    def reset(self, y_past, u_past) -> None:
        self.controller.reset(y_past, u_past)

    def step(self, y, r):
        return np.asarray(self.controller.step(y, r), dtype=float) + self.offset_V

    def __getattr__(self, name: str):  # preview_steps, last_info, tracks_reference
        return getattr(self.controller, name)


class PacedLoop:
    """A run of the PID on the twin behind a served HMI (:class:`~tests.hmi._inproc.InProc`).

    Starts ``DISARMED`` as ``flexmpc hmi --twin`` does; :meth:`close` stops both.
    """

    def __init__(self, duration_s: float = 600.0, level_N: float = 12.0) -> None:
        twin = FlexurePrinterTwin(seed=0)
        self.clock = PacedClock()
        self.machine = SwitchMachine(SimulatedMachine(twin, seed=0, simulated_time=True,
                                                      start_V=[0.0, -2.0]))
        opts = {"input_limits_V": twin.input_limits_V, "control_period_s": twin.control_period_s}
        self.primary = SwitchController(make_controller("pid", **opts))
        # a slow approach (1 V/s): APPROACH lasts seconds, long enough for a page to show it
        config = SupervisorConfig(engagement=EngagementConfig(
            handover_N=2.0, liftoff_N=2.0, approach_rate_V_per_s=1.0))
        self.supervisor = Supervisor(
            self.primary, twin.input_limits_V, twin.control_period_s,
            fallback=make_controller("pid", **opts),
            config=config, call=InlineCall(self.clock.now), timer=self.clock.now,
        )
        self.link = HmiLink((5.0, 20.0))
        self.hmi = InProc(link=self.link, info={
            "period_s": twin.control_period_s, "controller": "pid", "fallback": "pid",
            "machine": "twin (simulated time, paced)", "tracking_error_N": 0.5,
            "retract_V": [0.0, -2.0]})
        self.runner = Runner(self.machine, self.supervisor,
                             ConstantReference(level_N, duration_s=1e6), clock=self.clock,
                             keep_trace=False, telemetry=self.link, arm_at_start=False)
        self.result = None
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, args=(duration_s,), daemon=True)
        self.thread.start()

    def _run(self, duration_s: float) -> None:
        try:
            self.result = self.runner.run(duration_s)
        except BaseException as exc:  # noqa: BLE001 - reported by close()
            self.error = exc

    @property
    def url(self) -> str:
        from tests.hmi._inproc import TOKEN

        return f"http://127.0.0.1:{self.hmi.port}/?token={TOKEN}"

    @property
    def state(self) -> str:
        return self.supervisor.state.value

    def stop_server(self) -> None:
        """The page's server goes away (the loop runs on): the link is lost."""
        self.hmi.close(unlink=False)

    def close(self) -> None:
        self.runner.request_stop("test over")
        self.thread.join(30)
        if not self.hmi.closed:
            self.hmi.close(unlink=False)
        self.link.unlink()
        if self.error is not None:
            raise self.error
