"""The HMI's process and options (issue 22): the token printed only when generated (D3), the
HMI's death noticed and the page restarted (D8), clear text and key files (D9), --seed (D18),
host names checked as text (D19); repeated no-op actions recorded once (D7)."""

from __future__ import annotations

import json
import logging
import os
import re
import signal
import time

import pytest

from flexmpc.cli import main
from flexmpc.hmi.link import HmiLink
from flexmpc.hmi.options import HmiOptions
from flexmpc.hmi.server import HmiConfig
from flexmpc.hmi.state import RunView
from tests.hmi.conftest import TOKEN, LiveHmi

GENERATED = "generated-token-0123456789abcdef"


# ------------------------------------------------------------------------------------ D3
def test_the_token_is_printed_only_when_generated():
    """D3: a token from $FLEXMPC_HMI_TOKEN is never printed; a generated one is (to open it)."""
    from flexmpc.hmi.process import HmiProcess
    from flexmpc.runtime.session import _hmi_line

    cfg = HmiConfig(token=GENERATED)
    proc = HmiProcess(process=None, base="http://127.0.0.1:8050/", port=8050, config=cfg)
    assert GENERATED in _hmi_line(proc, token_generated=True)
    line = _hmi_line(proc, token_generated=False)
    assert GENERATED not in line and "http://127.0.0.1:8050/" in line and "FLEXMPC_HMI_TOKEN" in line


@pytest.mark.network
def test_a_token_from_the_environment_is_not_printed():
    """D3, end to end: `flexmpc hmi` with $FLEXMPC_HMI_TOKEN prints its address, not the token."""
    h = LiveHmi(["--controller", "pid", "--duration-s", "4"])
    try:
        assert h.get("/api/state", TOKEN)[0] == 200
    finally:
        out = h.stop()
    assert "HMI at http://127.0.0.1:" in out and TOKEN not in out


# ------------------------------------------------------------------------------------ D7
def test_repeated_noop_retracts_add_at_most_20_records():
    """D7: 20 s (simulated) of retract requests while DISARMED, one each period (2000): the
    run's transitions grow by one, the HMI's events by two, not by thousands."""
    from tests.runtime.conftest import PI, Harness

    link = HmiLink((5.0, 20.0))
    try:
        from flexmpc.hmi.ring import SlotRing

        h = Harness(primary=PI())
        inbox = SlotRing(name=link.inbox.name)
        sent = []

        def on_period(runner, t_s):
            if t_s >= 0.5 and t_s < 20.5:  # the first retract acts, the others find DISARMED
                sent.append(t_s)
                inbox.write_bytes(json.dumps({"id": len(sent), "action": "retract",
                                              "source": "browser 0abc at 127.0.0.1"}).encode())

        h.runner.telemetry = link
        h.runner.on_period = on_period
        res = h.run(21.0)
        inbox.close()
        assert len(sent) >= 1990
        operator = [t for t in res.transitions if "operator retract" in t.cause]
        assert 1 <= len(operator) <= 20, len(operator)
        assert link.noops_unrecorded >= 1900
        assert len(json.dumps(res.summary["transitions"] if "transitions" in res.summary
                              else [t.cause for t in res.transitions])) < 20_000
        view = RunView()
        reader = SlotRing(name=link.events.name)
        for raw in reader.read_bytes():
            view.add_event(json.loads(raw))
        reader.close()
        acks = [e for e in view.events if e.get("kind") == "ack"]
        assert 1 <= len(acks) <= 20
    finally:
        link.unlink()


# ------------------------------------------------------------------------------------ D8
@pytest.mark.network
@pytest.mark.wallclock  # 2 s is the requirement on a real process's death, on the wall clock
def test_the_hmis_death_is_warned_within_2_s_and_it_is_restarted_3_times(caplog):
    """D8: SIGKILL of the HMI process: a warning within 2 s (real time: the watchdog waits on
    the process's sentinel; 2 s is the requirement, detection takes milliseconds), a restart
    on the same port with its address logged, at most 3 restarts."""
    from flexmpc.hmi.process import HmiWatchdog, start_hmi

    caplog.set_level(logging.WARNING, logger="flexmpc.hmi")
    link = HmiLink((5.0, 20.0))
    cfg = HmiConfig(host="127.0.0.1", port=0, token=GENERATED, rings=link.names,
                    info={"period_s": 0.01})
    proc = start_hmi(cfg)
    dog = HmiWatchdog(proc, show_token=False).start()
    try:
        port = proc.port
        for n in range(1, 5):
            pid = proc.process.pid
            t_kill = time.time()
            os.kill(pid, signal.SIGKILL)
            t_end = time.monotonic() + 60
            while time.monotonic() < t_end and len(dog.report()["warnings"]) < 2 * n - 1:
                time.sleep(0.02)
            death = dog.report()["warnings"][2 * n - 2]
            assert "signal 9" in death["message"]
            assert death["wall_time"] - t_kill < 2.0
            if n <= 3:
                while time.monotonic() < t_end and len(dog.report()["warnings"]) < 2 * n:
                    time.sleep(0.05)
                restarted = dog.report()["warnings"][2 * n - 1]["message"]
                assert restarted == f"HMI restarted ({n} of 3) at http://127.0.0.1:{port}/"
                assert proc.process.pid != pid and proc.port == port
        assert "not restarted" in dog.report()["warnings"][-1]["message"]
        assert dog.restarts == 3
    finally:
        dog.stop()
        proc.stop()
        link.unlink()
    logged = [r.getMessage() for r in caplog.records]
    assert sum("HMI restarted" in m for m in logged) == 3
    assert not any(GENERATED in m for m in logged)  # show_token=False: never logged


@pytest.mark.network
@pytest.mark.wallclock  # the same 2 s requirement, end to end through `flexmpc hmi`
def test_the_run_json_records_the_hmis_death(tmp_path):
    """D8, end to end: `flexmpc hmi` whose page process is killed: the run goes on, the
    restart's address is printed, the run's JSON names the death and the restart."""
    import psutil

    out = tmp_path / "run.json"
    h = LiveHmi(["--controller", "pid", "--duration-s", "12", "--json", str(out)])
    try:
        kids = [c for c in psutil.Process(h.proc.pid).children(recursive=True)
                if "spawn_main" in " ".join(c.cmdline())]
        assert len(kids) == 1
        t_kill = time.time()
        kids[0].kill()
        h.proc.wait(90)  # the 12 s run goes on to its end
    finally:
        text = h.stop()
    run = json.loads(out.read_text())
    hmi = run["hmi"]
    assert hmi["restarts"] == 1
    death = hmi["warnings"][0]
    assert "signal 9" in death["message"] and death["wall_time"] - t_kill < 2.0
    assert re.search(r"HMI restarted \(1 of 3\) at http://127\.0\.0\.1:\d+/", text)
    assert any("HMI process stopped" in w["message"] for w in run["warnings"])


# ------------------------------------------------------------------------------------ D9
def test_clear_text_off_loopback_is_warned(caplog, monkeypatch):
    """D9: --insecure-http on a non-loopback address starts, with a warning that says what it
    gives away."""
    monkeypatch.setenv("FLEXMPC_HMI_TOKEN", TOKEN)
    caplog.set_level(logging.WARNING, logger="flexmpc.hmi")
    HmiOptions(host="0.0.0.0", port=0, insecure_http=True)
    msgs = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any("plain HTTP" in m and "0.0.0.0" in m and "clear text" in m for m in msgs)
    caplog.clear()
    HmiOptions(host="127.0.0.1", port=0, insecure_http=True)
    assert not caplog.records


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660])
def test_a_key_others_can_read_is_refused(tmp_path, capsys, monkeypatch, mode):
    """D9: --hmi-key is checked as the OPC UA keys are: not readable by the group or others."""
    monkeypatch.setenv("FLEXMPC_HMI_TOKEN", TOKEN)
    assert main(["certs", "--out", str(tmp_path / "pki"), "--name", "hmi"]) == 0
    key = tmp_path / "pki" / "hmi_key.pem"
    os.chmod(key, mode)
    rc = main(["hmi", "--twin", "--controller", "pid", "--host", "0.0.0.0", "--hmi-cert",
               str(tmp_path / "pki" / "hmi_cert.der"), "--hmi-key", str(key),
               "--duration-s", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "--hmi-key" in err and f"{mode:04o}" in err and "Traceback" not in err


def test_a_key_of_another_user_is_refused(tmp_path, monkeypatch):
    """D9: a key file another user owns is refused."""
    from flexmpc.errors import InputError
    from flexmpc.runtime.security import check_key_file, make_self_signed

    _, key = make_self_signed(tmp_path / "pki", "hmi")
    check_key_file(key, "--hmi-key")
    monkeypatch.setattr(os, "geteuid", lambda: os.stat(key).st_uid + 1)
    with pytest.raises(InputError, match="--hmi-key .* belongs to user id"):
        check_key_file(key, "--hmi-key")


# ------------------------------------------------------------------------------------ D18
def test_a_negative_seed_names_seed(capsys):
    """D18: `hmi --seed -1` names --seed, not --plant."""
    assert main(["hmi", "--twin", "--controller", "pid", "--seed", "-1", "--duration-s", "1"]) == 2
    err = capsys.readouterr().err
    assert "--seed" in err and "--plant" not in err


# ------------------------------------------------------------------------------------ D19
@pytest.mark.parametrize("host", ["999.1.1.1", "1.2.3", "256.0.0.1", "1.2.3.4.5", "-a.example",
                                  "a..b", "12345"])
def test_a_host_is_checked_as_text_before_any_resolver(host, capsys, monkeypatch):
    """D19: such hosts are refused with exit 2 naming the option, without asking the resolver
    (the HMI's own process would have)."""
    import socket

    def no_resolver(*a, **k):
        raise AssertionError("the resolver was asked")

    monkeypatch.setattr(socket, "getaddrinfo", no_resolver)
    monkeypatch.setenv("FLEXMPC_HMI_TOKEN", TOKEN)
    assert main(["hmi", "--twin", "--controller", "pid", "--host", host, "--insecure-http",
                 "--duration-s", "1"]) == 2
    err = capsys.readouterr().err
    assert "--host" in err and "0 to 255" in err
    assert main(["run", "--machine", "twin", "--controller", "pid", "--hmi", f"{host}:8050",
                 "--insecure-http", "--duration-s", "1"]) == 2
    assert "--hmi" in capsys.readouterr().err


def test_valid_hosts_pass_the_text_check():
    from flexmpc.runtime.security import check_host_name

    for host in ("127.0.0.1", "255.255.255.255", "::1", "printer.local", "a-b.example.",
                 "localhost", "x1"):
        assert check_host_name(host) == host


def test_a_name_that_does_not_resolve_exits_2_without_a_traceback(capsys):
    """D19: resolution errors at bind (serve-twin) and connect (run) exit 2, no traceback."""
    rc = main(["serve-twin", "--host", "no-such-host.invalid", "--insecure", "--duration-s", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "--host" in err and "no-such-host.invalid" in err
    assert "Traceback" not in err
    rc = main(["run", "--machine", "opc.tcp://no-such-host.invalid:4840", "--insecure",
               "--controller", "pid", "--duration-s", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "--machine" in err and "Traceback" not in err


def test_hmi_without_twin_still_refused_first(capsys):
    assert main(["hmi", "--duration-s", "1"]) == 2
    assert "--twin" in capsys.readouterr().err


# ------------------------------------------------------------------------ issue 24, item 1
@pytest.mark.parametrize(("argv", "armed"), [
    (["hmi", "--twin", "--controller", "pid", "--port", "0"], False),
    (["run", "--machine", "twin", "--controller", "pid", "--hmi", "0", "--duration-s", "5"], True),
])
def test_hmi_twin_waits_disarmed_off_the_web_and_run_hmi_arms_as_run_does(argv, armed,
                                                                           monkeypatch):
    """``flexmpc hmi --twin`` starts DISARMED with the roller lifted (the retract command) and
    waits for Arm; ``flexmpc run --hmi`` arms at its start as ``run`` does without the page."""
    import flexmpc.runtime.session as session

    seen = {}

    class Stop(Exception):
        pass

    def no_run(machine, *args, **kwargs):
        seen.update(kwargs, start_V=machine.initial_command_V.tolist())
        raise Stop

    monkeypatch.setattr(session, "run_session", no_run)
    monkeypatch.setenv("FLEXMPC_HMI_TOKEN", TOKEN)
    with pytest.raises(Stop):
        main(argv)
    assert seen["arm_at_start"] is armed
    if not armed:
        assert seen["start_V"] == [0.0, -2.0]
    assert seen["hmi"].info["tracking_error_N"] == 0.5  # the page's least force range


def test_the_help_says_who_arms():
    from typer.testing import CliRunner

    from flexmpc.cli import app

    hmi = CliRunner().invoke(app, ["hmi", "--help"], env={"COLUMNS": "200"}).output
    run = CliRunner().invoke(app, ["run", "--help"], env={"COLUMNS": "200"}).output
    assert "starts DISARMED" in hmi and "until the operator arms" in hmi
    assert "arms at its start as without the page" in " ".join(run.split())
