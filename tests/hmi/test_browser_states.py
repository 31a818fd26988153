"""The page follows the machine (issue 24): headless Chromium on a supervised run of the twin in
simulated time, paced to the wall clock (:mod:`tests.hmi._paced`), with faults forced on cue.

Controls enabled per state, the server's own refusals, set points and RMSE marked while not
engaged, the force axis' least range, a refused set point at its field, the alarm banner on a
forced DEGRADED and SAFE that latches until a page holding the lock acknowledges it, values grey
and marked stale when the link is lost.  Every wait is on a condition (``WebDriverWait``).
Screenshots go to ``$FLEXMPC_HMI_SHOTS`` (e.g. ``/tmp/hmi_shots``) or the test's own folder.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.network]

SECRET_KEY = "flexmpc-hmi-page-secret"


@pytest.fixture
def shots(tmp_path) -> Path:
    """Where the screenshots go."""
    d = Path(os.environ["FLEXMPC_HMI_SHOTS"]) if os.environ.get("FLEXMPC_HMI_SHOTS") else tmp_path
    d.mkdir(parents=True, exist_ok=True)
    return d


@pytest.fixture
def loop():
    from tests.hmi._paced import PacedLoop

    lp = PacedLoop()
    yield lp
    lp.close()


def _until(d, pred, what: str, timeout_s: float = 30.0, loop=None):
    """Wait for ``pred(d)`` (a condition, polled); on time-out say what and where the run was."""
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait

    try:
        return WebDriverWait(d, timeout_s, poll_frequency=0.1).until(pred)
    except TimeoutException:
        where = "" if loop is None else f"; supervisor {loop.state}, transitions: " + "; ".join(
            t.cause for t in loop.supervisor.transitions[-6:])
        raise AssertionError(f"timed out waiting for {what}{where}") from None


def _js(d, script: str):
    return d.execute_script("return " + script)


def _text(d, element_id: str) -> str:
    return d.find_element("id", element_id).text


def _enabled(d, element_id: str) -> bool:
    return d.find_element("id", element_id).is_enabled()


def _open(browser, loop, **size):
    d = browser(**size)
    d.get(loop.url)
    _until(d, lambda d: _js(d, "window.hmi.client && window.hmi.state && !window.hmi.stale"),
           "the live page", loop=loop)
    return d


def _take_lock(d, loop):
    d.find_element("id", "btn-lock").click()
    _until(d, lambda d: "you hold control" in _text(d, "lock-status"), "the lock", loop=loop)


def _arm(d, loop, until=("RUNNING",)):
    d.find_element("id", "btn-arm").click()
    _until(d, lambda d: d.find_element("id", "confirm").is_displayed(), "the confirmation")
    d.find_element("id", "confirm-yes").click()
    _until(d, lambda d: _text(d, "supervisor-state") in until, f"{' or '.join(until)} on the page",
           loop=loop)


def _secret(d) -> str:
    return _js(d, f"sessionStorage.getItem('{SECRET_KEY}')")


def _controls(d) -> dict:
    return {b: _enabled(d, b) for b in ("btn-lock", "btn-arm", "btn-disarm", "btn-setpoint",
                                        "btn-retract")}


def test_the_controls_follow_the_supervisors_state(browser, loop, shots):
    d = _open(browser, loop)
    # the run starts DISARMED and waits: a watching page may only take the lock or retract
    _until(d, lambda d: _text(d, "supervisor-state") == "DISARMED", "DISARMED", loop=loop)
    assert _controls(d) == {"btn-lock": True, "btn-arm": False, "btn-disarm": False,
                            "btn-setpoint": False, "btn-retract": True}
    _take_lock(d, loop)
    _until(d, lambda d: _enabled(d, "btn-arm"), "Arm enabled once the readings are good")
    assert _controls(d) == {"btn-lock": True, "btn-arm": True, "btn-disarm": False,
                            "btn-setpoint": True, "btn-retract": True}
    assert "Disarm applies in RUNNING, DEGRADED, FALLBACK, APPROACH" in _text(d, "control-note")
    # not engaged: no set point in large type, the reference marked as the next one, no RMSE
    assert _text(d, "setpoint-inner-N") == "—" and _text(d, "setpoint-outer-N") == "—"
    assert "not engaged" in _text(d, "setpoint-note") and "12.0 / 12.0 N" in _text(
        d, "setpoint-note")
    assert "marked" in d.find_element("id", "row-setpoint").get_attribute("class")
    assert _text(d, "rmse-inner-N") == "—"
    # the server refuses what does not apply, not only the page
    secret = _secret(d)
    code, body = loop.hmi.post("/api/action", {"action": "disarm"}, page=secret)
    assert code == 409 and "disarm does not apply while DISARMED" in body["error"]
    if os.environ.get("FLEXMPC_HMI_SHOTS"):  # the shot: some of the chart's window filled
        _until(d, lambda d: _js(d, "window.hmi.last.now.time_s") > 15, "15 s of run")
    d.save_screenshot(str(shots / "hmi_disarmed.png"))
    # arm: APPROACH (touchdown), then RUNNING; Arm off, Disarm on in both
    d.find_element("id", "btn-arm").click()
    d.find_element("id", "confirm-yes").click()
    _until(d, lambda d: _text(d, "supervisor-state") == "APPROACH", "APPROACH", loop=loop)
    assert not _enabled(d, "btn-arm") and _enabled(d, "btn-disarm")
    assert "touchdown" in _text(d, "setpoint-note")
    _until(d, lambda d: _text(d, "supervisor-state") == "RUNNING", "RUNNING", loop=loop)
    assert not _enabled(d, "btn-arm") and _enabled(d, "btn-disarm")
    assert "Arm applies in FALLBACK, SAFE, DISARMED (now RUNNING)" in _text(d, "control-note")
    code, body = loop.hmi.post("/api/action", {"action": "arm", "confirmed": True}, page=secret)
    assert code == 409 and "arm does not apply while RUNNING" in body["error"]
    # engaged: the set points in large type, unmarked; the RMSE counts
    _until(d, lambda d: _js(d, "window.hmi.last.now.engaged") == 1, "engaged", loop=loop)
    _until(d, lambda d: _text(d, "setpoint-inner-N") == "12.00", "the set point shown")
    _until(d, lambda d: "marked" not in d.find_element("id", "row-setpoint").get_attribute(
        "class") and _text(d, "rmse-inner-N") != "—", "set point and RMSE unmarked")
    assert _text(d, "setpoint-note") == ""
    # the force axis: at least +-0.5 N (the tracking bound) around the set point
    lo, hi = _js(d, "window.hmi.yRange")
    assert lo <= 12.0 - 0.5 and hi >= 12.0 + 0.5
    lo, hi = _js(d, "window.hmi.forceRangeOf([12, 12, 13], 11.98, 12.03, 0.5)")
    assert lo <= 11.5 and hi >= 13.5 and hi - lo < 2.2  # the set points' span and +-0.5 N
    lo, hi = _js(d, "window.hmi.forceRangeOf([12], 11.98, 12.03, 0.8)")
    assert lo <= 11.2 and hi >= 12.8  # a wider tracking bound widens it
    if os.environ.get("FLEXMPC_HMI_SHOTS"):  # the shot: a whole chart window at steady state
        _until(d, lambda d: _js(d, "window.hmi.last.engagement.since_wall_time") is not None
               and _js(d, "window.hmi.last.now.wall_time_s - "
                          "window.hmi.last.engagement.since_wall_time") > 31,
               "a steady chart window", timeout_s=45)
        d.save_screenshot(str(shots / "hmi_running.png"))
    # disarm: LIFTOFF, then DISARMED; the answer's text goes with its state
    d.find_element("id", "btn-disarm").click()
    _until(d, lambda d: _text(d, "supervisor-state") == "DISARMED", "DISARMED after disarm",
           loop=loop)
    _until(d, lambda d: "lifting off" not in _text(d, "action-result"),
           "the lift-off's answer gone with its state")
    _until(d, lambda d: "RMSE of the last engagement" in _text(d, "rmse-label"),
           "the RMSE marked as the last engagement's")
    assert "marked" in d.find_element("id", "row-rmse").get_attribute("class")


def test_a_refused_set_point_is_marked_at_its_field(browser, loop, shots):
    d = _open(browser, loop)
    _take_lock(d, loop)
    field = d.find_element("id", "sp-inner")
    _until(d, lambda d: field.get_attribute("value") == "12.0", "the field at the reference")
    field.clear()
    field.send_keys("25")
    d.find_element("id", "btn-setpoint").click()
    err = d.find_element("id", "sp-error")
    _until(d, lambda d: err.is_displayed(), "the reason at the field")
    assert "inner 25 N is above the allowed 5 to 20 N" in err.text
    assert "invalid" in field.get_attribute("class") and field.get_attribute("aria-invalid")
    assert "invalid" not in d.find_element("id", "sp-outer").get_attribute("class")
    assert not d.find_element("id", "confirm").is_displayed()  # nothing asked, nothing sent
    assert not any(e.get("action") == "setpoint" for e in loop.hmi.events())
    d.save_screenshot(str(shots / "hmi_refused_setpoint.png"))
    field.send_keys("\b\b14")  # typing clears the mark
    _until(d, lambda d: not err.is_displayed(), "the mark cleared")
    assert "invalid" not in field.get_attribute("class")
    # the server refuses it as well, with the same limits
    code, body = loop.hmi.post("/api/action", {"action": "setpoint", "inner_N": 25, "outer_N": 12,
                                               "confirmed": True}, page=_secret(d))
    assert code == 400 and "outside the allowed [5, 20] N" in body["error"]


def test_the_banner_latches_degraded_and_safe_until_acknowledged(browser, loop, shots):
    d = _open(browser, loop)
    watcher = _open(browser, loop, width=1100, height=900)
    _take_lock(d, loop)
    _until(d, lambda d: _enabled(d, "btn-arm"), "Arm enabled")
    _arm(d, loop)
    _until(d, lambda d: _js(d, "window.hmi.last.now.engaged") == 1, "engaged", loop=loop)
    banner = d.find_element("id", "alarm-banner")
    assert not banner.is_displayed()
    # a forced DEGRADED (three NaN readings): the supervisor recovers, the alarm stays
    loop.machine.nan_periods = 3
    _until(d, lambda d: banner.is_displayed() and _text(d, "alarm-banner-tag") == "DEGRADED",
           "the DEGRADED banner", loop=loop)
    _until(d, lambda d: loop.state == "RUNNING" and _text(d, "supervisor-state") == "RUNNING",
           "recovered", loop=loop)
    _until(d, lambda d: "cleared" in _text(d, "alarm-banner-state"), "cleared, unacknowledged")
    assert banner.is_displayed() and "unacknowledged" in _text(d, "alarm-banner-state")
    assert "p3" in banner.get_attribute("class") and "LOW" in _text(d, "alarm-banner-priority")
    # a forced SAFE (NaN for longer than the hold): the HIGH alarm goes first
    loop.machine.nan_periods = 60
    _until(d, lambda d: _text(d, "alarm-banner-tag") == "SAFE", "the SAFE banner", loop=loop)
    assert "p1" in banner.get_attribute("class") and "HIGH" in _text(d, "alarm-banner-priority")
    assert "not finite" in _text(d, "alarm-banner-text")
    assert _text(d, "alarm-banner-more") == "+1 more"
    rows = d.find_elements("css selector", "#alarm-rows tr")
    assert [r.get_attribute("data-tag") for r in rows] == ["SAFE", "DEGRADED"]
    # the alarm list is apart from the operator's actions
    assert "SAFE" not in _text(d, "actions") and "DEGRADED" not in _text(d, "actions")
    _until(watcher, lambda w: _text(w, "alarm-banner-tag") == "SAFE", "the banner on the other page")
    assert not _enabled(watcher, "btn-ack") and not _enabled(watcher, "btn-ack-all")
    d.save_screenshot(str(shots / "hmi_alarm.png"))
    # acknowledging needs the lock: the watcher's page (its own secret) and a bare token refused
    code, body = loop.hmi.post("/api/ack", {"tag": None}, page=_secret(watcher))
    assert code == 409 and "needs the control lock" in body["error"]
    assert loop.hmi.post("/api/ack", {"tag": "SAFE"})[0] == 409
    assert [a.tag for a in loop.hmi.server.alarms.listed() if a.unacked] == ["SAFE", "DEGRADED"]
    # the holder acknowledges all: DEGRADED (cleared) goes, SAFE (active) stays, acknowledged
    d.find_element("id", "btn-ack-all").click()
    _until(d, lambda d: "acked" in banner.get_attribute("class"), "the banner acknowledged")
    assert _text(d, "alarm-banner-tag") == "SAFE" and "acknowledged" in _text(
        d, "alarm-banner-state")
    assert [r.get_attribute("data-tag") for r in d.find_elements(
        "css selector", "#alarm-rows tr")] == ["SAFE"]
    _until(d, lambda d: "alarm SAFE acknowledged by browser" in _text(d, "actions"),
           "the acknowledgement in the operator's actions")
    # arming again ends SAFE: acknowledged and cleared, the alarm leaves; the banner goes
    _until(d, lambda d: _enabled(d, "btn-arm"), "Arm enabled again", loop=loop)
    _arm(d, loop, until=("APPROACH", "RUNNING"))
    _until(d, lambda d: not banner.is_displayed(), "no banner", loop=loop)
    assert _text(d, "alarm-count") == "none"


def test_values_grey_and_marked_stale_when_the_link_is_lost(browser, loop, shots):
    d = _open(browser, loop)
    _take_lock(d, loop)
    _until(d, lambda d: _enabled(d, "btn-arm"), "Arm enabled")
    _arm(d, loop)
    live_colour = d.find_element("id", "force-inner-N").value_of_css_property("color")
    assert "stale" not in d.find_element("tag name", "body").get_attribute("class")
    loop.stop_server()
    _until(d, lambda d: "stale" in d.find_element("tag name", "body").get_attribute("class"),
           "the page marked stale")
    _until(d, lambda d: d.find_element("id", "stale-banner").is_displayed(), "the stale banner")
    assert "LINK LOST" in _text(d, "stale-title") and "stale" in _text(d, "stale-text")
    grey = d.find_element("id", "force-inner-N").value_of_css_property("color")
    assert grey != live_colour and grey == "rgba(93, 102, 115, 1)"
    assert "is-stale" in d.find_element("id", "supervisor-state").get_attribute("class")
    assert _text(d, "connection") == "link lost"
    assert _text(d, "lock-status") == "control: unknown (link lost)"  # not a broken "control:"
    assert not any(_enabled(d, b) for b in ("btn-lock", "btn-arm", "btn-disarm", "btn-setpoint"))
    assert _enabled(d, "btn-retract")  # never withheld
    assert "RETRACT" in _text(d, "control-note")
    d.save_screenshot(str(shots / "hmi_link_lost.png"))

