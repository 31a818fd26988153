"""The HMI in a real browser: headless Chromium drives the page of a live `flexmpc hmi --twin`."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

# wallclock: a live `flexmpc hmi --twin` runs in real time and Chromium renders on its own
# schedule
pytestmark = [pytest.mark.browser, pytest.mark.network, pytest.mark.wallclock]

SHOT = Path(os.environ.get("FLEXMPC_HMI_SCREENSHOT", "")) if os.environ.get(
    "FLEXMPC_HMI_SCREENSHOT") else None


def _text(d, element_id: str) -> str:
    return d.find_element("id", element_id).text


def _wait(pred, timeout_s: float = 15.0, what: str = "condition", hmi=None):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(0.1)
    tail = "" if hmi is None else "; events: " + "; ".join(str(e) for e in hmi.events()[-12:])
    raise AssertionError(f"timed out waiting for {what}{tail}")


def _open(browser, live_hmi, timeout_s: float = 15.0, **size):
    d = browser(**size)
    d.get(live_hmi.url)
    _wait(lambda: d.execute_script("return window.hmi && window.hmi.client"), timeout_s=timeout_s,
          what="the live channel")
    return d


def test_page_is_refused_without_the_token(browser, live_hmi):
    d = browser()
    d.get(live_hmi.base + "/")
    body = d.find_element("tag name", "body").text
    assert "401" in body
    assert not d.find_elements("id", "force-inner-N")
    d.get(live_hmi.base + "/?token=wrong-token-wrong-token")
    assert "401" in d.find_element("tag name", "body").text
    d.get(live_hmi.base + "/api/state")
    assert "401" in d.find_element("tag name", "body").text and "force" not in d.page_source


def _num(text: str) -> float | None:
    """The number a value cell shows, ``None`` for a dash (not engaged) or nothing yet."""
    try:
        return float(text)
    except ValueError:
        return None


def test_values_update_live_and_the_run_waits_disarmed(browser, live_hmi, tmp_path):
    d = _open(browser, live_hmi)
    assert "token=" not in d.current_url  # the token went into a cookie, out of the address bar
    ids = ("force-inner-N", "force-outer-N")
    # the loop starts after its controller compiled: a minute on a loaded two-core machine
    _wait(lambda: all(_num(_text(d, i)) is not None for i in ids), timeout_s=90,
          what="first values")
    # `flexmpc hmi --twin` starts DISARMED, the roller lifted, and waits for Arm
    _wait(lambda: d.execute_script("return window.hmi.last.now.time_s") > 3.0, what="3 s of run")
    assert _text(d, "supervisor-state") == "DISARMED"
    assert [(e["to"], e["cause"]) for e in live_hmi.events() if e.get("kind") == "transition"] \
        == [("DISARMED", "started disarmed")]
    assert all(abs(_num(_text(d, i))) < 1.0 for i in ids)  # off the web
    assert _text(d, "setpoint-inner-N") == "—" and "not engaged" in _text(d, "setpoint-note")
    t0 = d.execute_script("return window.hmi.last.now.time_s")
    n0 = d.execute_script("return window.hmi.updates")
    _wait(lambda: d.execute_script("return window.hmi.last.now.time_s") > t0 + 1.0,
          what="the run time moving on the page")  # the twin runs on
    assert d.execute_script("return window.hmi.updates") > n0  # frames keep arriving
    seen = set()
    _wait(lambda: seen.add((_text(d, "force-inner-N"), _text(d, "force-outer-N")))
          or len(seen) > 1, what="the measured forces changing (noise)")
    # the charts hold points, the model and the timing panels are filled in
    assert d.execute_script("return window.hmi.last.stats.periods") > 100
    assert "m.npz" in _text(d, "model")
    shot = tmp_path / "hmi.png"
    assert d.save_screenshot(str(shot)) and shot.stat().st_size > 20_000


def test_arm_setpoint_and_retract_act_on_the_controller_and_are_logged(browser, live_hmi):
    d = _open(browser, live_hmi)
    watcher = _open(browser, live_hmi, width=1000, height=800)
    # retract: one click, no lock, no confirmation
    d.find_element("id", "btn-retract").click()
    _wait(lambda: _text(d, "supervisor-state") == "DISARMED", what="DISARMED after retract")
    # arm needs the lock: the buttons are disabled until this page takes it
    assert not d.find_element("id", "btn-arm").is_enabled()
    d.find_element("id", "btn-lock").click()
    _wait(lambda: d.find_element("id", "btn-arm").is_enabled(), what="the lock")
    # the other page sees who holds control and may not act
    _wait(lambda: "control: browser" in _text(watcher, "lock-status"), what="lock visible to others")
    assert not watcher.find_element("id", "btn-arm").is_enabled()
    code, body = live_hmi.post("/api/action", {"action": "arm", "confirmed": True,
                                               "client": watcher.execute_script("return window.hmi.client")})
    assert code == 409 and "lock" in body["error"]
    # arm asks for a confirmation; cancelling does nothing
    d.find_element("id", "btn-arm").click()
    assert d.find_element("id", "confirm").is_displayed()
    d.find_element("id", "confirm-no").click()
    _wait(lambda: "cancelled" in _text(d, "action-result"), what="the arm cancelled")
    assert _text(d, "supervisor-state") == "DISARMED"
    assert not any(e.get("action") == "arm" for e in live_hmi.events())
    d.find_element("id", "btn-arm").click()
    d.find_element("id", "confirm-yes").click()
    # the loop acknowledges (on a loaded machine the NN-MPC may overrun and hand over to the
    # fallback right after, which the supervisor may do; the arm itself must have happened)
    _wait(lambda: any(e.get("kind") == "ack" and e["action"] == "arm" and e["ok"]
                      for e in live_hmi.events()), what="the arm acknowledged", hmi=live_hmi)
    _wait(lambda: "operator armed" in _text(d, "transitions"), what="the arm on the page")
    _wait(lambda: _text(d, "supervisor-state") not in ("SAFE", "DISARMED"), what="armed on the page",
          hmi=live_hmi)
    # a set point outside the allowed range is refused by the server, not only by the page
    lo, hi = d.execute_script("return [+document.getElementById('sp-inner').min, +document.getElementById('sp-inner').max]")
    secret = d.execute_script("return sessionStorage.getItem('flexmpc-hmi-page-secret')")
    code, body = live_hmi.post("/api/action", {"action": "setpoint", "confirmed": True,
                                               "inner_N": hi + 5, "outer_N": lo}, page=secret)
    assert code == 400 and "outside" in body["error"]
    code, body = live_hmi.post("/api/action", {"action": "setpoint",
                                               "inner_N": lo, "outer_N": lo}, page=secret)
    assert code == 400 and "confirmation" in body["error"]
    # a set point in range, with the confirmation: the controller follows it
    target = round(min(hi - 0.5, 14.0), 1)
    for i in ("sp-inner", "sp-outer"):
        el = d.find_element("id", i)
        el.clear()
        el.send_keys(str(target))
    d.find_element("id", "btn-setpoint").click()
    d.find_element("id", "confirm-yes").click()
    _wait(lambda: _num(_text(d, "setpoint-inner-N")) == target, timeout_s=30,
          what="the new set point (after the touchdown and the ramp)", hmi=live_hmi)
    _wait(lambda: abs(_num(_text(d, "force-inner-N")) - target) < 0.6
          and abs(_num(_text(d, "force-outer-N")) - target) < 0.6, timeout_s=20,
          what="forces at the new set point")
    _wait(lambda: _num(_text(watcher, "setpoint-outer-N")) == target, what="the other page")
    # retract again, then the log: every action with its time and source
    d.find_element("id", "btn-retract").click()
    _wait(lambda: _text(d, "supervisor-state") == "DISARMED", what="DISARMED after the second retract")
    acks = [e for e in live_hmi.events() if e.get("kind") == "ack"]
    done = [(e["action"], e["ok"]) for e in acks]
    assert ("retract", True) in done and ("arm", True) in done and ("setpoint", True) in done
    assert all(e["source"].startswith("browser ") and e["wall_time"] > 0 for e in acks)
    causes = [e["cause"] for e in live_hmi.events() if e.get("kind") == "transition"]
    assert any(c.startswith("operator armed (browser") for c in causes)
    assert any(c.startswith(f"operator set point {target:g} / {target:g} N") for c in causes)
    actions_text = _text(d, "actions")
    assert "arm by browser" in actions_text and "set point" in actions_text
    d.find_element("id", "btn-lock").click()  # release
    _wait(lambda: "control: free" in _text(watcher, "lock-status"), what="the lock released")
    if SHOT is not None:  # docs/img/hmi.png: re-arm and let the set point settle first
        d.find_element("id", "btn-lock").click()
        _wait(lambda: d.find_element("id", "btn-arm").is_enabled(), what="the lock")
        d.find_element("id", "btn-arm").click()
        d.find_element("id", "confirm-yes").click()
        _wait(lambda: d.execute_script("return window.hmi.last.now.engaged") == 1,
              timeout_s=30, what="engaged again", hmi=live_hmi)
        _wait(lambda: d.execute_script("return window.hmi.last.now.wall_time_s - "
                                       "window.hmi.last.engagement.since_wall_time") > 31,
              timeout_s=60, what="a whole chart window engaged")
        d.save_screenshot(str(SHOT))
        d.find_element("id", "btn-retract").click()  # as the test found it, for the next one
        _wait(lambda: _text(d, "supervisor-state") == "DISARMED", what="DISARMED again")
        d.find_element("id", "btn-lock").click()
        _wait(lambda: "control: free" in _text(watcher, "lock-status"), what="released again")


SECRET_KEY = "flexmpc-hmi-page-secret"


def test_the_pages_secret_survives_a_reload_and_keeps_the_lock(browser, live_hmi):
    """D1: the page's secret lives in its tab's sessionStorage: a reload keeps it and, within
    the lock's 10 s lease, the lock; another tab has its own; no page ever receives another's."""
    d = _open(browser, live_hmi)
    secret = d.execute_script(f"return sessionStorage.getItem('{SECRET_KEY}')")
    assert secret and len(secret) >= 32
    page_id = d.execute_script("return window.hmi.client")
    assert page_id and page_id not in secret
    d.find_element("id", "btn-lock").click()
    _wait(lambda: "you hold control" in _text(d, "lock-status"), what="the lock")
    # the module's earlier tests left Chromium pages open on this two-core machine: more time
    other = _open(browser, live_hmi, timeout_s=45.0, width=1000, height=800)
    other_secret = other.execute_script(f"return sessionStorage.getItem('{SECRET_KEY}')")
    assert other_secret and other_secret != secret
    _wait(lambda: page_id in str(other.execute_script("return window.hmi.holder")),
          what="the holder's public id on the other page")
    d.refresh()
    _wait(lambda: d.execute_script("return window.hmi.client") == page_id, what="the same page id")
    assert d.execute_script(f"return sessionStorage.getItem('{SECRET_KEY}')") == secret
    _wait(lambda: "you hold control" in _text(d, "lock-status"), what="the lock after the reload")
    assert d.find_element("id", "btn-arm").is_enabled()
    assert not other.find_element("id", "btn-arm").is_enabled()
    seen = other.execute_script("return JSON.stringify(window.hmi.last)") + other.page_source
    assert secret not in seen and page_id in seen
    # the other page, with the holder's public id, still cannot act
    code, _ = live_hmi.post("/api/action", {"action": "arm", "confirmed": True, "client": page_id})
    assert code == 409
    d.find_element("id", "btn-lock").click()  # release
    _wait(lambda: "control: free" in _text(other, "lock-status"), what="the lock released")
