"""Shared pieces of the runtime tests: a small PI controller, command checks, certificates, ports."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from flexmpc.control import ConstantController
from flexmpc.control.protocol import ControllerInfo
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime import (
    InlineCall,
    Runner,
    SimulatedClock,
    SimulatedMachine,
    Supervisor,
    SupervisorConfig,
)
from flexmpc.runtime.faults import FaultyController, FaultyMachine, RecordingMachine
from flexmpc.sim import ConstantReference

LIMITS_V = np.array([[0.0, 7.0], [-3.0, 4.0]])
U0_V = np.array([4.75, 1.0])
RETRACT_V = np.array([0.0, -2.0])


class PI:
    """Decoupled PI force controller for the tests (integrator starts at the last command)."""

    preview_steps = 1

    def __init__(self, kp=0.02, ki=2.0, dt=0.01):
        self.kp, self.ki, self.dt = kp, ki, dt
        self.i = np.zeros(2)
        self.last_info = ControllerInfo()
        self.resets = 0

    def reset(self, y_past, u_past):
        self.i = np.asarray(u_past, dtype=float)[-1].copy()
        self.resets += 1

    def step(self, y, r):
        e = np.asarray(r, dtype=float)[0] - np.asarray(y, dtype=float)
        self.i = np.clip(self.i + self.ki * self.dt * e, LIMITS_V[:, 0], LIMITS_V[:, 1])
        return self.i + self.kp * e


class Harness:
    """A supervised run on the twin in simulated time with faults, recording every command."""

    def __init__(self, faults=(), *, primary=None, fallback=None, config=None, seed=0):
        self.clock = SimulatedClock()
        twin = FlexurePrinterTwin(seed=seed)
        self.recorder = RecordingMachine(
            FaultyMachine(SimulatedMachine(twin, seed=seed), faults), timer=self.clock.now
        )
        # a constant command holds the force it gives: that force is the set point it "tracks"
        level = 12.0
        if primary is None:
            primary = ConstantController(U0_V)
            y0 = FlexurePrinterTwin(seed=seed).reset(seed=seed)
            level = tuple(float(v) for v in y0)
        self.primary = FaultyController(primary, faults, advance=self.clock.advance)
        self.config = config or SupervisorConfig()
        self.supervisor = Supervisor(
            self.primary, twin.input_limits_V, twin.control_period_s, fallback=fallback,
            config=self.config, call=InlineCall(self.clock.now), timer=self.clock.now,
        )
        self.runner = Runner(
            self.recorder, self.supervisor, ConstantReference(level, duration_s=1e6),
            clock=self.clock,
        )

    def run(self, duration_s):
        self.result = self.runner.run(duration_s)
        return self.result

    @property
    def states(self):
        """The states of the run's periods (the lift-off after it left out)."""
        s = self.result.summary
        return self.result.states[: s["periods"] - s["liftoff_periods"]]

    @property
    def run_y_N(self):
        """The readings of the run's periods (the lift-off after it left out)."""
        s = self.result.summary
        return self.result.y_N[: s["periods"] - s["liftoff_periods"]]

    def transitions(self):
        return [(t.from_state.value, t.to_state.value, t.cause) for t in self.result.transitions]


def assert_commands_safe(commands, *, limits_V=LIMITS_V, max_step_V=0.5, u_start=U0_V,
                         n_periods=None, final=RETRACT_V):
    """Every command finite, within limits and rate; one per period (+ the final retract)."""
    u = np.asarray(commands, dtype=float)
    assert u.ndim == 2 and u.shape[1] == 2
    assert np.all(np.isfinite(u)), "a non-finite command was sent"
    assert np.all(u >= limits_V[:, 0]) and np.all(u <= limits_V[:, 1]), "a command left the limits"
    steps = np.abs(np.diff(np.vstack([u_start, u]), axis=0))
    assert steps.max() <= max_step_V + 1e-9, f"rate limit broken: step {steps.max()} V"
    if n_periods is not None:
        # exactly one command per period, then the ramp to the retract command at 0.2 V per
        # period (if it is not there yet) and the retract command once more, last
        ramp = int(np.ceil(np.max(np.abs(u[n_periods - 1] - RETRACT_V)) / 0.2 - 1e-9))
        assert u.shape[0] == n_periods + ramp + 1, (u.shape[0], n_periods, ramp)
    if final is not None:
        assert np.array_equal(u[-1], final), "the last command is not the retract command"


def log_rows_on_disk(log):
    """The rows of the live run log ``log`` that are on disk now (None before its first
    flush)."""
    from flexmpc.errors import InputError
    from flexmpc.runtime.runlog import read_run_log

    try:
        return read_run_log(log)
    except InputError:  # no part yet
        return None


@pytest.fixture(scope="session")
def pki(tmp_path_factory):
    """Self-signed server and client certificates."""
    from flexmpc.runtime.security import make_self_signed

    d = tmp_path_factory.mktemp("pki")
    server = make_self_signed(d, "server")
    client = make_self_signed(d, "client")
    other = make_self_signed(d, "intruder")
    return {"server": server, "client": client, "intruder": other, "dir": d}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def port():
    return free_port()


@pytest.fixture
def make_harness():
    return Harness


@pytest.fixture
def check_commands():
    return assert_commands_safe


@pytest.fixture
def make_pi():
    return PI


class ServerThread:
    """A :class:`~flexmpc.runtime.opcua_server.TwinServer` on its own event loop in a thread."""

    def __init__(self, server):
        import asyncio
        import threading

        self.server = server
        self.loop = asyncio.new_event_loop()
        self._stop = None
        self._started = threading.Event()
        self.error = None
        self.thread = threading.Thread(target=self._main, daemon=True)

    def _main(self):
        import asyncio

        async def main():
            self._stop = asyncio.Event()
            try:
                await self.server.start()
            except BaseException as exc:  # noqa: BLE001
                self.error = exc
                self._started.set()
                return
            self._started.set()
            await self.server.run(self._stop)

        self.loop.run_until_complete(main())
        self.loop.close()

    def __enter__(self):
        self.thread.start()
        assert self._started.wait(20), "the server did not start"
        if self.error is not None:
            raise self.error
        return self.server

    def stop(self):
        if self.thread.is_alive():
            self.loop.call_soon_threadsafe(self._stop.set)
            self.thread.join(10)
            assert not self.thread.is_alive(), "the server did not stop"

    def __exit__(self, *exc):
        self.stop()


@pytest.fixture
def server_thread():
    return ServerThread
