"""The loop delay over OPC UA (lock-step twin server on loopback): AppliedCommandSeq through the
server's extra delay line, the design check, and CommandSeq in serial-number order."""

from __future__ import annotations

import numpy as np
import pytest

from flexmpc.control.registry import make_controller
from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime import InlineCall, Runner, SimulatedClock, Supervisor, SupervisorConfig
from flexmpc.runtime.opcua_client import OpcUaMachine
from flexmpc.runtime.opcua_server import TwinServer
from flexmpc.runtime.outcome import run_outcome
from flexmpc.runtime.security import ClientSecurity, ServerSecurity
from flexmpc.sim import ConstantReference

pytestmark = pytest.mark.network


def _run(port, server_thread, *, extra, design=None, duration_s=1.0):
    twin = FlexurePrinterTwin(seed=0)
    srv = TwinServer(twin, port=port, security=ServerSecurity(insecure=True), lock_step=True,
                     extra_delay_periods=extra)
    with server_thread(srv):
        m = OpcUaMachine(f"opc.tcp://127.0.0.1:{port}",
                         security=ClientSecurity(None, None, None, None, None, insecure=True),
                         timeout_s=3.0)
        try:
            clock = SimulatedClock()
            pid = make_controller("pid", input_limits_V=twin.input_limits_V,
                                  control_period_s=0.01)
            sup = Supervisor(pid, twin.input_limits_V, 0.01, call=InlineCall(clock.now),
                             timer=clock.now, config=SupervisorConfig(tracking_loss=False))
            res = Runner(m, sup, ConstantReference(12.0, duration_s=1e6), clock=clock,
                         design_delay_periods=design).run(duration_s)
        finally:
            m.close()
    return res.summary


@pytest.mark.parametrize("extra", [0, 2])
def test_the_client_measures_the_servers_delay_every_period(port, server_thread, extra):
    s = _run(port, server_thread, extra=extra)
    ld = s["loop_delay_periods"]
    d = 1 + extra  # the fast twin's own delay is one period
    assert ld["design_periods"] == d
    assert ld["histogram"][str(d)] == s["periods"] - ld["histogram"].get("unknown", 0)
    assert ld["histogram"].get("unknown", 0) <= d


def test_a_model_designed_for_another_delay_is_refused_over_opcua(port, server_thread):
    s = _run(port, server_thread, extra=1, design=1)
    assert "measured delay is 2 period(s)" in s["loop_delay_periods"]["mismatch"]
    assert s["final_state"] == "SAFE"
    assert run_outcome(s, max_rmse_N=0.5)["exit_status"] == 2


def test_an_older_command_seq_is_refused(port, server_thread):
    """The hardening issue's replay: a command with CommandSeq 50 after 100 is not applied."""
    srv = TwinServer(FlexurePrinterTwin(seed=0), port=port,
                     security=ServerSecurity(insecure=True), lock_step=True)
    srv.record_commands = True
    with server_thread(srv):
        m = OpcUaMachine(f"opc.tcp://127.0.0.1:{port}",
                         security=ClientSecurity(None, None, None, None, None, insecure=True),
                         timeout_s=3.0)
        try:
            m.connect()
            m._seq = 99
            m.write(np.array([4.0, 1.0]))  # seq 100: taken
            m.read()
            assert m.extras()["applied_command_seq"] == 100
            m._seq = 49
            m.write(np.array([6.5, 3.5]))  # seq 50: older, refused
            y, _ = m.read()
            st = m.status()
            assert st["status"].startswith("rejected: CommandSeq 50 does not advance on 100")
            assert m.extras()["applied_command_seq"] == 100
            assert np.allclose(st["applied_command_V"], [4.0, 1.0])
            # a client that reconnects goes on from the server's counter
            m.reconnect()
            m.write(np.array([4.1, 1.0]))
            m.read()
            assert m.extras()["applied_command_seq"] == m.extras()["command_seq"]
            assert m.status()["status"] == "ok"
        finally:
            m.close()
    got = np.asarray(srv.commands_received)
    assert not np.any(np.all(np.isclose(got, [6.5, 3.5]), axis=1))
