"""OPC UA on loopback: the secure loop, a server restart mid-run, refused clients, the watchdog."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from tests.conftest import wait_until

from flexmpc.plant import FlexurePrinterTwin
from flexmpc.runtime import (
    Backoff,
    InlineCall,
    MachineConnectionError,
    Runner,
    SimulatedClock,
    State,
    Supervisor,
    WallClock,
)
from flexmpc.runtime.faults import RecordingMachine
from flexmpc.runtime.opcua_client import OpcUaMachine
from flexmpc.runtime.opcua_server import TwinServer
from flexmpc.runtime.security import ClientSecurity, ServerSecurity
from flexmpc.sim import ConstantReference

pytestmark = pytest.mark.network

USERS = {"operator": "correct horse"}


def _server(pki, port, *, lock_step=True, insecure=False, trust=True):
    cert, key = pki["server"]
    sec = ServerSecurity(
        cert, key, trusted_client_certs=(pki["client"][0],) if trust else (), users=USERS,
        insecure=insecure,
    )
    return TwinServer(FlexurePrinterTwin(seed=0), port=port, security=sec, lock_step=lock_step)


def _client(pki, port, *, who="client", password="correct horse", insecure=False, timeout_s=1.0):
    cert, key = pki[who]
    sec = ClientSecurity(cert, key, pki["server"][0], "operator", password, insecure=insecure)
    return OpcUaMachine(f"opc.tcp://127.0.0.1:{port}", security=sec, timeout_s=timeout_s)


def test_secure_loop_closes_with_sign_and_encrypt(pki, port, server_thread, check_commands, make_pi):
    srv = _server(pki, port)
    srv.record_commands = True
    with server_thread(srv):
        assert srv.host == "127.0.0.1"
        m = _client(pki, port, timeout_s=3.0)
        assert m.security.insecure is False
        rec = RecordingMachine(m)
        # the lock-step server steps once per command: simulated time, as `flexmpc run` runs
        # against it (default_clock), so every one of the 150 periods is sent and counted
        clock = SimulatedClock()
        sup = Supervisor(make_pi(), np.array([[0.0, 7.0], [-3.0, 4.0]]), 0.01,
                         call=InlineCall(clock.now), timer=clock.now)
        res = Runner(rec, sup, ConstantReference(12.0), clock=clock).run(1.5)
        m.close()
    received = np.asarray(srv.commands_received)
    sent = np.asarray(rec.commands_V)
    assert np.array_equal(received, sent), "the server did not receive exactly what was sent"
    check_commands(sent, u_start=rec.initial_command_V)
    s = res.summary
    assert s["disconnected_periods"] == 0 and s["reconnects"] == 0
    assert s["periods"] - s["liftoff_periods"] == 150 and s["skipped_periods"] == 0
    assert s["missed_deadlines"] == 0
    # no fault took the loop to FALLBACK or SAFE before the end of the run
    stops = [t for t in res.transitions if t.to_state in (State.SAFE, State.FALLBACK)]
    assert stops == []
    assert (res.transitions[-1].to_state, res.transitions[-1].cause) == (State.DISARMED, "run finished")
    assert s["mean_force_N"][0] == pytest.approx(12.0, abs=1.0)


@pytest.mark.wallclock  # a real server's stop and restart under a real-time loop
def test_server_restart_mid_run_reconnects_disarmed(pki, port, server_thread, check_commands,
                                                     make_pi):
    first = server_thread(_server(pki, port))
    first.__enter__()
    second_server = _server(pki, port)
    second_server.record_commands = True
    second = server_thread(second_server)
    m = _client(pki, port, timeout_s=0.5)
    rec = RecordingMachine(m)
    sup = Supervisor(make_pi(), np.array([[0.0, 7.0], [-3.0, 4.0]]), 0.01)
    events = {}
    running, done = threading.Event(), threading.Event()

    def restart():
        # each step waits for what it needs, not for a fixed time: the loop has run 30
        # periods, the server stops, the loop has seen the loss (SAFE), the new server starts
        running.wait(60)
        if done.is_set():
            return
        first.stop()
        while sup.state is not State.SAFE and not done.is_set():
            time.sleep(0.01)
        second.__enter__()

    def operator(runner, t_s):
        if t_s >= 0.3:
            running.set()
        got = len(second_server.commands_received)
        if runner.reconnects and "reconnected_at" not in events:
            events["reconnected_at"] = got  # commands the new server has received
            events["state_after_reconnect"] = runner.supervisor.state
        # 40 commands after the reconnect (the ramp to the retract command takes 24), arm;
        # 60 commands after the arm, stop
        if "reconnected_at" in events and got - events["reconnected_at"] >= 40 \
                and "armed" not in events:
            events["armed"] = got
            events["commands_before_arm"] = got
            runner.request_arm()
        if "armed" in events and got - events["armed"] >= 60:
            runner.request_stop("test done")

    t = threading.Thread(target=restart)
    t.start()
    try:
        runner = Runner(rec, sup, ConstantReference(12.0), clock=WallClock(),
                        backoff=Backoff(0.05, 0.2, 60), on_period=operator)
        res = runner.run(20.0)  # bound; the operator stops it 60 commands after arming
    finally:
        done.set()
        running.set()
        t.join()
        m.close()
        second.stop()
        first.stop()
    causes = [(tr.from_state.value, tr.to_state.value, tr.cause) for tr in res.transitions]
    lost = [c for c in causes if c[2].startswith("connection lost")]
    assert lost and lost[0][1] == "SAFE"
    assert events["state_after_reconnect"] is State.SAFE
    # between the reconnect and the operator's arm, only SAFE; then RUNNING
    after = causes[causes.index(lost[0]) + 1 :]
    assert after[0] == ("SAFE", "SAFE", "reconnected; disarmed until armed")
    assert after[1] == ("SAFE", "RUNNING", "operator armed")
    assert res.summary["stop_cause"] == "test done"
    assert res.summary["reconnects"] == 1
    assert res.summary["disconnected_periods"] > 0
    # every command the new server received is finite, in limits, rate-limited from the
    # command it applied when the client came back
    got = np.asarray(second_server.commands_received)
    assert len(got) > 50
    check_commands(got, u_start=np.array([4.75, 1.0]), final=np.array([0.0, -2.0]))
    # until the arm, the new server only saw the ramp to the retract command
    ramp = got[: events["commands_before_arm"]]
    assert len(ramp) >= 10
    assert np.all(np.diff(ramp[:, 0]) <= 1e-12) and np.all(np.diff(ramp[:, 1]) <= 1e-12)


@pytest.mark.wallclock  # a refused client must fail in bounded real time, not hang
@pytest.mark.parametrize("case", ["wrong password", "untrusted certificate", "insecure client"])
def test_refused_clients(pki, port, server_thread, case):
    with server_thread(_server(pki, port)):
        if case == "wrong password":
            m = _client(pki, port, password="wrong")
        elif case == "untrusted certificate":
            m = _client(pki, port, who="intruder")
        else:
            m = OpcUaMachine(
                f"opc.tcp://127.0.0.1:{port}", security=ClientSecurity(insecure=True), timeout_s=1.0
            )
        try:
            t0 = time.monotonic()
            with pytest.raises(MachineConnectionError):
                m.connect()
            assert time.monotonic() - t0 < 15
        finally:
            m.close()


@pytest.mark.wallclock  # the real-time server's own ticks, on the wall clock
def test_realtime_server_watchdog_retracts(pki, port, server_thread):
    srv = _server(pki, port, lock_step=False)
    with server_thread(srv):
        m = _client(pki, port)
        try:
            m.connect()
            assert m.mode == "realtime"
            y0, s0 = m.read()
            # the counter advances with the server's 10 ms ticks (polled, no fixed wait)
            wait_until(lambda: m.read()[1] > s0,
                       "the real-time server's measurement counter advancing", timeout_s=10.0)
            _, s_write = m.read()
            m.write(np.array([4.75, 1.0]))

            def retracted():  # the status is only read (never a command) while polling
                st = m.status()
                return st if st["applied_command_V"] == [0.0, -2.0] else None

            st = wait_until(retracted, "the watchdog's retract", timeout_s=10.0)
            _, s_retracted = m.read()
        finally:
            m.close()
    assert st["status"] == "watchdog: retracting"
    assert st["applied_command_V"] == [0.0, -2.0]
    # counted in the server's ticks, not in seconds: 20 periods without a command, then the
    # ramp of 0.2 V a period from 4.75 V (24 periods)
    assert s_retracted - s_write >= 20 + 23


def test_server_refuses_to_start_insecure_without_the_flag(pki, tmp_path):
    from flexmpc.cli import main
    from flexmpc.errors import InputError

    with pytest.raises(InputError, match="cert_path and key_path"):
        ServerSecurity()
    with pytest.raises(InputError, match="needs a user"):
        ServerSecurity(*pki["server"])
    assert main(["serve-twin", "--port", "4999", "--duration-s", "0.1"]) == 2
    assert main(["run", "--machine", "http://127.0.0.1:4840", "--controller", "constant",
                 "--u-V", "4.75", "1.0", "--insecure"]) == 2


def test_opcua_machine_is_a_plant_for_simulate_closed_loop(pki, port, server_thread):
    from flexmpc.control import ConstantController
    from flexmpc.plant import Plant
    from flexmpc.sim import simulate_closed_loop

    srv = _server(pki, port)
    with server_thread(srv):
        m = _client(pki, port, timeout_s=3.0)
        try:
            m.connect()  # the period and limits come from the machine
            assert isinstance(m, Plant)
            res = simulate_closed_loop(m, ConstantController([4.75, 1.0]), ConstantReference(12.0),
                                       0.3)
        finally:
            m.close()
    assert srv.steps == 30  # lock-step: one step per command
    assert np.all(np.isfinite(res.y_N)) and res.y_N.shape == (30, 2)
    assert np.all(np.abs(res.y_N - 13.0) < 1.0)
