// flexmpc HMI page: one WebSocket for the live frames, POST for the actions, uPlot charts.
// The controls follow the supervisor's state (the server sends where each action applies), the
// values turn grey and are marked stale when the link is lost, and the alarms latch until a page
// holding the control lock acknowledges them. One time base: local time (ISO 8601).
"use strict";
(function () {
  const WINDOW_S = 30;
  const STALE_MS = 1500;  // no frame, or no new period of the loop, this long: the values are stale
  const $ = (id) => document.getElementById(id);
  const hmi = (window.hmi = {
    updates: 0, rate: 0, draws: 0, drawMs: 0, client: null, holder: null, last: null, frames: [],
    stale: true, staleSince: null, live: false, state: null, alarms: null, yRange: null,
  });
  // This page's own secret: what acts and what the control lock binds. Kept in this tab's
  // sessionStorage (a reload of the tab keeps it, another tab has its own); sent only in this
  // page's requests and once on its live channel; the server never sends it to any page.
  const SECRET_KEY = "flexmpc-hmi-page-secret";
  function pageSecret() {
    let s = null;
    try { s = sessionStorage.getItem(SECRET_KEY); } catch (e) { s = null; }
    if (!s || !/^[A-Za-z0-9_-]{32,128}$/.test(s)) {
      const b = new Uint8Array(24);
      crypto.getRandomValues(b);
      s = Array.from(b, (x) => x.toString(16).padStart(2, "0")).join("");
      try { sessionStorage.setItem(SECRET_KEY, s); } catch (e) { /* private mode: this load only */ }
    }
    return s;
  }
  const secret = pageSecret();
  let info = {}, spRange = [0, 30], actionStates = {}, lastLock = null, ended = false;
  let lastFrameAt = 0, lastK = null, lastKAt = 0, lastWall = null;
  const tr = { t: [], fi: [], fo: [], ri: [], ro: [], ui: [], uo: [] };
  let dirty = false;

  // ---------------------------------------------------------------------------- time
  // One time base: the local time of the loop's periods, ISO 8601; the date (and the zone)
  // once, in the header; the lists and the charts give the time of day.
  const pad = (v, n = 2) => String(v).padStart(n, "0");
  function zone(d) {
    const m = -d.getTimezoneOffset(), a = Math.abs(m);
    return (m >= 0 ? "+" : "-") + pad(Math.floor(a / 60)) + ":" + pad(a % 60);
  }
  function isoDateTime(s) {
    const d = new Date(s * 1000);
    return `${d.getFullYear()}-${pad(d.getMonth() + 1)}-${pad(d.getDate())} ` +
      `${pad(d.getHours())}:${pad(d.getMinutes())}:${pad(d.getSeconds())} ${zone(d)}`;
  }
  function timeOfDay(s, tenths = true) {
    if (typeof s !== "number" || !isFinite(s)) return "—";
    const d = new Date(s * 1000);
    const t = `${pad(d.getHours())}:${pad(d.getMinutes())}:${pad(d.getSeconds())}`;
    return tenths ? t + "." + Math.floor(d.getMilliseconds() / 100) : t;
  }

  // ------------------------------------------------------------------------- charts
  // The force axis shows at least +- max(0.5 N, the tracking bound) around the set points, so
  // the load cell's quantisation at steady state is not blown up to a full-height barcode.
  function forceRange(u, dmin, dmax) {
    hmi.yRange = forceRangeOf(tr.ri.concat(tr.ro), dmin, dmax, Number(info.tracking_error_N));
    return hmi.yRange;
  }
  function forceRangeOf(setpoints, dmin, dmax, bound) {
    const half = Math.max(0.5, bound || 0.5);
    const sp = setpoints.filter((v) => v !== null && isFinite(v));
    let lo, hi;
    if (sp.length) { lo = Math.min(...sp) - half; hi = Math.max(...sp) + half; }
    else if (dmin !== null && isFinite(dmin)) { const c = (dmin + dmax) / 2; lo = c - half; hi = c + half; }
    else { lo = 0; hi = 2 * half; }
    if (dmin !== null && isFinite(dmin)) { lo = Math.min(lo, dmin); hi = Math.max(hi, dmax); }
    const m = 0.02 * (hi - lo);
    return [lo - m, hi + m];
  }
  hmi.forceRangeOf = forceRangeOf;
  function timeTicks(u, splits) {  // tenths where the ticks are closer than a second
    const tenths = splits.length > 1 && splits[1] - splits[0] < 0.999;
    return splits.map((v) => timeOfDay(v, tenths));
  }
  function mkChart(el, series, yLabel, yRange) {
    const axis = { stroke: "#8b97a6", grid: { stroke: "#2b3340" }, ticks: { stroke: "#2b3340" } };
    const opts = {
      width: el.clientWidth || 800, height: 240, pxAlign: 0,
      // a strip chart: always the last WINDOW_S seconds, the newest at the right
      scales: { x: { time: true, range: (u, lo, hi) => (hi === null ? [0, WINDOW_S] : [hi - WINDOW_S, hi]) },
        y: yRange ? { range: yRange } : {} },
      axes: [{ ...axis, label: "local time", values: timeTicks },
        { ...axis, label: yLabel, size: 60 }],
      legend: { live: false },
      cursor: { drag: { x: false, y: false } },
      series: [{ label: "time" }].concat(series),
    };
    return new uPlot(opts, [[], ...series.map(() => [])], el);
  }
  const cForce = mkChart($("chart-force"), [
    { label: "inner", stroke: "#56B4E9", width: 1 },
    { label: "outer", stroke: "#E69F00", width: 1 },
    { label: "set point inner", stroke: "#c9e8fa", width: 2, dash: [8, 5] },
    { label: "set point outer", stroke: "#f7d98c", width: 2, dash: [8, 5] },
  ], "force, N", forceRange);
  const cCmd = mkChart($("chart-command"), [
    { label: "inner", stroke: "#56B4E9", width: 1.5 },
    { label: "outer", stroke: "#E69F00", width: 1.5 },
  ], "command, V");
  function resize() {
    for (const [c, id] of [[cForce, "chart-force"], [cCmd, "chart-command"]]) {
      c.setSize({ width: $(id).clientWidth, height: 240 });
    }
  }
  window.addEventListener("resize", resize);

  function addTrace(t) {
    if (!t || !t.t || !t.t.length) return;
    if (tr.t.length && t.t[0] < tr.t[tr.t.length - 1]) for (const k in tr) tr[k].length = 0;
    for (const k in tr) Array.prototype.push.apply(tr[k], t[k]);
    const tmin = tr.t[tr.t.length - 1] - WINDOW_S;
    let cut = 0;
    while (cut < tr.t.length && tr.t[cut] < tmin) cut++;
    if (cut) for (const k in tr) tr[k].splice(0, cut);
    dirty = true;
  }
  const DRAW_MS = 100;  // charts redraw at most 10 times a second; the numbers on every frame
  let lastDraw = 0;
  function draw(now) {
    if (dirty && now - lastDraw >= DRAW_MS) {
      lastDraw = now;
      const t0 = performance.now();
      cForce.setData([tr.t, tr.fi, tr.fo, tr.ri, tr.ro]);
      cCmd.setData([tr.t, tr.ui, tr.uo]);
      dirty = false;
      hmi.draws++;
      hmi.drawMs = 0.9 * hmi.drawMs + 0.1 * (performance.now() - t0);
    }
    requestAnimationFrame(draw);
  }
  requestAnimationFrame(draw);

  // ------------------------------------------------------------------------- values
  const fmt = (v, d) => (v === null || v === undefined || Number.isNaN(v) ? "—" : Number(v).toFixed(d));
  const finite = (v) => typeof v === "number" && isFinite(v);
  function setText(id, text) { const el = $(id); if (el && el.textContent !== text) el.textContent = text; }
  function setClass(el, cls, on) { if (el.classList.contains(cls) !== on) el.classList.toggle(cls, on); }
  const applies = (action, st) => !!(actionStates[action] && actionStates[action].includes(st));
  const where = (action) => (actionStates[action] || []).join(", ");

  function showSetpoints(n) {
    const engaged = n.engaged > 0, st = n.state;
    const spOk = finite(n.sp_inner_N) && finite(n.sp_outer_N);
    const ref = `${fmt(n.ref_inner_N, 1)} / ${fmt(n.ref_outer_N, 1)} N`;
    setText("setpoint-inner-N", spOk ? fmt(n.sp_inner_N, 2) : "—");
    setText("setpoint-outer-N", spOk ? fmt(n.sp_outer_N, 2) : "—");
    let note = "";
    if (!engaged) {
      if (st === "APPROACH") note = "touchdown: the set point is the hand-over force";
      else if (st === "LIFTOFF") note = "lifting off: the set point ramps down";
      else if (st === "DISARMED" || st === "SAFE") note = `not engaged · after arming: ${ref}`;
      else note = `engaging · ramping to ${ref}`;
    }
    setText("setpoint-note", note);
    setClass($("row-setpoint"), "marked", !engaged);
  }

  function showRmse(m) {
    const e = m.engagement || {};
    const have = m.rmse_N && m.rmse_N[0] !== null;
    setText("rmse-inner-N", have ? fmt(m.rmse_N[0], 3) : "—");
    setText("rmse-outer-N", have ? fmt(m.rmse_N[1], 3) : "—");
    let label = "RMSE since engagement, N";
    if (e.engaged && e.since_wall_time) label = `RMSE since engagement ${timeOfDay(e.since_wall_time, false)}, N`;
    else if (have && e.since_wall_time) {
      label = `RMSE of the last engagement ${timeOfDay(e.since_wall_time, false)}–${timeOfDay(e.until_wall_time, false)}, N`;
    } else if (!e.engaged) label = "RMSE: not engaged yet";
    setText("rmse-label", label);
    setClass($("row-rmse"), "marked", !e.engaged);
  }

  function showNow(m) {
    const n = m.now;
    if (n) {
      setText("force-inner-N", fmt(n.force_inner_N, 2));
      setText("force-outer-N", fmt(n.force_outer_N, 2));
      showSetpoints(n);
      setText("command-inner-V", fmt(n.u_inner_V, 3));
      setText("command-outer-V", fmt(n.u_outer_V, 3));
      if (finite(n.wall_time_s)) {
        lastWall = n.wall_time_s;
        setText("clock", isoDateTime(n.wall_time_s));
        setText("values-time", "at " + timeOfDay(n.wall_time_s));
      }
      const a = $("sp-inner"), b = $("sp-outer");  // the fields start at the reference
      if (a.value === "" && b.value === "" && document.activeElement !== a && document.activeElement !== b) {
        a.value = fmt(n.ref_inner_N, 1); b.value = fmt(n.ref_outer_N, 1);
      }
      setText("source", "command: " + n.source + (n.status !== "-" ? " · " + n.status : ""));
      setText("run-time", fmt(n.time_s, 1) + " s");
      if (n.k !== lastK) { lastK = n.k; lastKAt = performance.now(); }
      if (n.state !== hmi.state) {
        if (hmi.state !== null) setText("action-result", "");  // an answer of another state
        hmi.state = n.state;
        const el = $("supervisor-state");
        el.textContent = n.state;
        el.className = "state state-" + n.state;
      }
      hmi.armable = n.armable > 0;
    }
    showRmse(m);
    if (m.counts) {
      const rows = Object.entries(m.counts).filter(([k, v]) => v > 0 || k === "ok");
      const src = m.sources || {};
      let html = rows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("");
      html += Object.entries(src).map(([k, v]) => `<tr><td>command from ${k}</td><td>${v}</td></tr>`).join("");
      const el = $("counts");
      if (el.dataset.html !== html) { el.innerHTML = html; el.dataset.html = html; }
    }
    const s = m.stats;
    if (s) {
      setText("period-p50", fmt(s.period_ms.p50, 3)); setText("period-p99", fmt(s.period_ms.p99, 3));
      setText("compute-p50", fmt(s.compute_ms.p50, 3)); setText("compute-p99", fmt(s.compute_ms.p99, 3));
      setText("solve-p50", fmt(s.solve_time_us.p50, 0)); setText("solve-p99", fmt(s.solve_time_us.p99, 0));
      setText("missed", `${s.missed_deadlines + s.skipped_periods} (${fmt(100 * s.missed_deadline_share, 3)} %)`);
      setText("periods", String(s.periods));
    }
    if (m.alarms) showAlarms(m.alarms);
    if (m.lock) showLock(m.lock);
    if (m.clients !== undefined) setText("viewers", m.clients + (m.clients === 1 ? " page" : " pages"));
    if (m.ended && !ended) { ended = true; }
    updateControls();
  }

  // --------------------------------------------------------------------------- alarms
  const PRIO = { 1: "1 HIGH", 2: "2 MEDIUM", 3: "3 LOW" };
  function alarmState(a) {
    if (a.state === "UNACK") return "active · unacknowledged";
    if (a.state === "ACKED") return "active · acknowledged";
    return `cleared ${timeOfDay(a.cleared_wall_time, false)} · unacknowledged`;
  }
  let alarmVersion = -1;
  function showAlarms(al) {
    hmi.alarms = al;
    if (al.version === alarmVersion) return;
    alarmVersion = al.version;
    const list = al.alarms || [];
    setText("alarm-count", list.length ? `${list.length} listed, ${al.unacked} unacknowledged` : "none");
    const body = $("alarm-rows");
    body.innerHTML = "";
    if (!list.length) {
      body.innerHTML = '<tr class="none"><td colspan="6">No alarms.</td></tr>';
    }
    for (const a of list) {
      const row = document.createElement("tr");
      row.dataset.tag = a.tag;
      row.className = (a.unacked ? "unacked" : "acked") + " p" + a.priority;
      row.innerHTML = '<td><span class="prio"></span></td><td class="t"></td><td class="tag"></td>' +
        '<td class="msg"></td><td class="st"></td><td></td>';
      const c = row.children;
      c[0].firstChild.textContent = PRIO[a.priority] || a.priority;
      c[0].firstChild.className = "prio p" + a.priority;
      c[1].textContent = timeOfDay(a.raised_wall_time) + (a.count > 1 ? ` (×${a.count})` : "");
      c[2].textContent = a.tag;
      c[3].innerHTML = '<div class="title"></div><div class="cause"></div>';
      c[3].firstChild.textContent = a.title;
      c[3].lastChild.textContent = a.message;
      c[3].title = "response: " + a.response;
      c[4].textContent = alarmState(a) + (a.acked_by ? ` by ${a.acked_by.split(" at ")[0]}` : "");
      if (a.unacked) {
        const b = document.createElement("button");
        b.className = "btn btn-ack-row"; b.textContent = "Ack"; b.dataset.tag = a.tag;
        b.onclick = () => acknowledge(a.tag);
        c[5].appendChild(b);
      }
      body.appendChild(row);
    }
    const top = list[0];
    const ban = $("alarm-banner");
    if (!top) { ban.classList.add("hidden"); return; }
    ban.className = "banner p" + top.priority + (top.unacked ? "" : " acked");
    ban.dataset.tag = top.tag;
    setText("alarm-banner-priority", PRIO[top.priority] || String(top.priority));
    $("alarm-banner-priority").className = "prio p" + top.priority;
    setText("alarm-banner-tag", top.tag);
    setText("alarm-banner-text", `${timeOfDay(top.last_wall_time, false)}  ${top.title} — ${top.message}`);
    $("alarm-banner-text").title = top.message + "\nresponse: " + top.response;
    setText("alarm-banner-state", alarmState(top) + (top.count > 1 ? ` · ×${top.count}` : ""));
    setText("alarm-banner-more", list.length > 1 ? `+${list.length - 1} more` : "");
  }

  // ----------------------------------------------------------------------- controls
  function showLock(lock) {
    lastLock = lock;
    hmi.holder = lock.holder;
    updateControls();
  }
  function lockText() {
    if (!hmi.live) return "control: unknown (link lost)";
    const lock = lastLock || {};
    const mine = lock.holder && lock.holder === hmi.client;
    if (mine) return "you hold control";
    return lock.holder ? "control: " + (lock.source || lock.holder) : "control: free";
  }
  function updateControls() {
    const lock = lastLock || {};
    const mine = !!(lock.holder && lock.holder === hmi.client);
    const live = hmi.live && !hmi.stale && !ended;
    const st = hmi.state;
    const el = $("lock-status");
    setText("lock-status", lockText());
    el.className = "pill" + (mine && hmi.live ? " pill-mine" : "");
    setText("btn-lock", mine ? "Release control" : "Take control");
    $("btn-lock").disabled = !hmi.live || !!(lock.holder && !mine);
    const can = mine && live;
    const arm = can && applies("arm", st) && hmi.armable !== false;
    $("btn-arm").disabled = !arm;
    $("btn-disarm").disabled = !(can && applies("disarm", st));
    const sp = can && applies("setpoint", st);
    $("btn-setpoint").disabled = !sp;
    $("sp-inner").disabled = !sp; $("sp-outer").disabled = !sp;
    const waiting = !!(hmi.alarms && hmi.alarms.unacked > 0);
    $("btn-ack").disabled = !(can && waiting && hmi.alarms.alarms[0] && hmi.alarms.alarms[0].unacked);
    $("btn-ack-all").disabled = !(can && waiting);
    for (const b of document.querySelectorAll(".btn-ack-row")) b.disabled = !can;
    setText("btn-arm", st === "FALLBACK" ? "Arm (back to primary)…" : "Arm…");
    // why a control is off, in one line
    let note = "";
    if (!hmi.live || hmi.stale) note = "The link is lost: no action but RETRACT until it is back.";
    else if (ended) note = "The run has ended.";
    else if (!mine) note = "";
    else {
      const why = [];
      if (!applies("arm", st)) why.push(`Arm applies in ${where("arm")}`);
      else if (hmi.armable === false) why.push("Arm waits for good readings");
      if (!applies("disarm", st)) why.push(`Disarm applies in ${where("disarm")}`);
      if (!applies("setpoint", st)) why.push(`set points apply in ${where("setpoint")}`);
      if (why.length) note = why.join("; ") + ` (now ${st}).`;
    }
    setText("control-note", note);
    setText("lock-note", mine ? "You control this run. Others watch."
      : lock.holder && hmi.live ? "Watching: " + (lock.source || lock.holder) + " holds control."
      : "Watching. Take control to arm, disarm, change set points or acknowledge alarms.");
  }

  function showInfo(h) {
    info = h.info || {};
    spRange = h.setpoint_range_N || spRange;
    actionStates = h.action_states || {};
    setText("sp-range", `allowed ${spRange[0]} to ${spRange[1]} N`);
    for (const id of ["sp-inner", "sp-outer"]) { $(id).min = spRange[0]; $(id).max = spRange[1]; }
    const m = info.model || {};
    const rows = [
      ["controller", (info.controller || "—") + (info.fallback ? " (fallback " + info.fallback + ")" : "")],
      ["machine", info.machine || "—"],
      ["period", info.period_s ? fmt(1000 * info.period_s, 1) + " ms" : "—"],
      ["run time", ""],
      ["model", m.file ? m.file.split("/").pop() : "none"],
      ["box, V", m.box_V ? m.box_V.map((r) => r.map((v) => fmt(v, 2)).join("…")).join(" / ") : "—"],
      ["force range, N", m.force_range_N ? m.force_range_N.map((r) => r.map((v) => fmt(v, 1)).join("…")).join(" / ") : "—"],
      ["chain", m.chain || "—"],
      ["tracking bound, N", info.tracking_error_N ? fmt(info.tracking_error_N, 2) : "—"],
      ["retract, V", info.retract_V ? info.retract_V.join(" / ") : "—"],
      ["run log", info.log || "not written"],
    ];
    const table = $("model");  // text only: a file name is never markup
    table.textContent = "";
    for (const [k, v] of rows) {
      const row = table.insertRow(), name = row.insertCell(), value = row.insertCell();
      name.textContent = k; value.textContent = v; value.title = v;
      if (k === "run time") value.id = "run-time";
    }
  }

  function addEvent(e) {
    if (e.kind === "fault" || (e.kind === "alarm" && e.what !== "acknowledged")) return;  // the alarm list
    const li = document.createElement("li");
    li.innerHTML = `<span class="t"></span><span class="m"></span>`;
    li.firstChild.textContent = timeOfDay(e.wall_time);
    let list;
    if (e.kind === "transition") {
      list = $("transitions");
      li.lastChild.textContent = e.from === e.to ? `${e.to}: ${e.cause}` : `${e.from} → ${e.to}: ${e.cause}`;
    } else {
      list = $("actions");
      if (e.kind === "ack") {
        li.lastChild.textContent = `${e.action} by ${e.source}: ${e.detail}`;
        li.lastChild.className = e.ok ? "ok" : "no";
        setText("action-result", `${timeOfDay(e.wall_time, false)} ${e.action}: ${e.detail}`);
        if (e.action === "setpoint" && !e.ok) fieldError(e.detail);
      } else if (e.kind === "request") {
        li.lastChild.textContent = `${e.action} requested by ${e.source}` +
          (e.detail && e.detail.inner_N !== undefined ? ` (${e.detail.inner_N} / ${e.detail.outer_N} N)` : "");
      } else if (e.kind === "alarm") {
        li.lastChild.textContent = `alarm ${e.tag} acknowledged by ${e.source}`;
      } else {
        li.lastChild.textContent = e.detail || e.kind;
      }
    }
    li.dataset.kind = e.kind;
    list.prepend(li);
    while (list.children.length > 200) list.lastChild.remove();
  }

  // --------------------------------------------------------------------------- stale
  function checkStale() {
    const now = performance.now();
    const noFrame = now - lastFrameAt > STALE_MS;
    const noPeriod = !ended && now - lastKAt > STALE_MS;
    const stale = !hmi.live || noFrame || noPeriod || ended;
    if (stale && !hmi.stale) hmi.staleSince = lastWall;
    if (stale !== hmi.stale) { hmi.stale = stale; setClass(document.body, "stale", stale); }
    const ban = $("stale-banner");
    setClass(ban, "hidden", !stale || lastFrameAt === 0);
    if (stale) {
      const since = hmi.staleSince !== null ? timeOfDay(hmi.staleSince, false) : "—";
      let title, text;
      if (ended) { title = "RUN ENDED"; text = `final values of ${since}; nothing below is live`; }
      else if (!hmi.live || noFrame) { title = "LINK LOST"; text = `the values below are stale, last update ${since}; reconnecting…`; }
      else { title = "NO NEW PERIODS"; text = `the loop has sent nothing since ${since}; the values below are stale`; }
      setText("stale-title", title); setText("stale-text", text);
      const st = $("supervisor-state");
      setClass(st, "is-stale", true);
      st.title = "last known state, " + since;
    } else {
      setClass($("supervisor-state"), "is-stale", false);
      $("supervisor-state").title = "";
    }
    const c = $("connection");
    const ctext = ended ? "run ended" : !hmi.live ? "link lost" : stale ? "no new periods" : "live";
    setText("connection", ctext);
    c.className = "pill " + (ctext === "live" ? "pill-on" : "pill-off");
    updateControls();
  }
  setInterval(checkStale, 250);

  // ---------------------------------------------------------------------- live channel
  let backoff = 250;
  function connect() {
    const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
    ws.onopen = () => {
      backoff = 250; hmi.live = true;
      ws.send(JSON.stringify({ type: "page", page: secret }));
    };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === "frame") {
        hmi.updates++; hmi.frames.push(performance.now()); hmi.last = m; lastFrameAt = performance.now();
        addTrace(m.trace); showNow(m);
      } else if (m.type === "page") {
        hmi.client = m.page;
        showLock(m.lock);
      } else if (m.type === "hello") {
        for (const k in tr) tr[k].length = 0;
        $("transitions").innerHTML = ""; $("actions").innerHTML = "";
        alarmVersion = -1; lastFrameAt = performance.now();
        showInfo(m); addTrace(m.trace); showNow(m);
        (m.events || []).forEach(addEvent);
        setText("action-result", "");
      } else if (m.type === "event") {
        addEvent(m.event);
      } else if (m.type === "lock") {
        showLock(m.lock); setText("viewers", m.clients + (m.clients === 1 ? " page" : " pages"));
      }
    };
    ws.onclose = () => {
      hmi.live = false; hmi.client = null;
      checkStale();
      setTimeout(connect, backoff); backoff = Math.min(4000, 2 * backoff);
    };
  }
  connect();
  setInterval(() => {
    const now = performance.now();
    hmi.frames = hmi.frames.filter((t) => t > now - 1000);
    hmi.rate = hmi.frames.length;
    setText("update-rate", String(hmi.rate));
  }, 500);

  // --------------------------------------------------------------------------- actions
  async function post(path, body) {
    let r, j = {};
    try {
      r = await fetch(path, {
        method: "POST", credentials: "same-origin",
        headers: { "Content-Type": "application/json", "X-HMI-Page": secret }, body: JSON.stringify(body),
      });
      j = await r.json().catch(() => ({}));
    } catch (e) {
      setText("action-result", `${body.action || "request"}: not sent, the server does not answer`);
      return { error: "not sent" };
    }
    if (!r.ok) { setText("action-result", (j.error || r.statusText)); j.error = j.error || r.statusText; }
    else if (j.queued) setText("action-result", (body.action || "action") + ": sent to the loop");
    return j;
  }
  function confirmThen(title, text, fn) {
    $("confirm-title").textContent = title; $("confirm-text").textContent = text;
    $("confirm").classList.remove("hidden");
    $("confirm-yes").onclick = () => { $("confirm").classList.add("hidden"); fn(); };
    $("confirm-no").onclick = () => { $("confirm").classList.add("hidden"); setText("action-result", title + ": cancelled"); };
  }
  function acknowledge(tag) {
    post("/api/ack", { tag: tag }).then((j) => { if (j.alarms) showAlarms(j.alarms); updateControls(); });
  }
  // a refused set point: marked at the field, with the reason beside it
  function fieldError(text, which) {
    const err = $("sp-error");
    err.textContent = text; err.classList.remove("hidden");
    for (const id of which || ["sp-inner", "sp-outer"]) { $(id).classList.add("invalid"); $(id).setAttribute("aria-invalid", "true"); }
  }
  function clearFieldError() {
    $("sp-error").classList.add("hidden"); $("sp-error").textContent = "";
    for (const id of ["sp-inner", "sp-outer"]) { $(id).classList.remove("invalid"); $(id).removeAttribute("aria-invalid"); }
  }
  function checkField(id, name) {
    const raw = $(id).value.trim(), v = Number(raw);
    if (raw === "" || !isFinite(v)) return `${name}: a number of newtons is needed`;
    if (v < spRange[0] || v > spRange[1]) {
      return `${name} ${v} N is ${v < spRange[0] ? "below" : "above"} the allowed ${spRange[0]} to ${spRange[1]} N`;
    }
    return "";
  }
  for (const id of ["sp-inner", "sp-outer"]) $(id).addEventListener("input", clearFieldError);
  $("btn-lock").onclick = () => {
    const mine = lastLock && lastLock.holder && lastLock.holder === hmi.client;
    post("/api/lock", { take: !mine }).then((j) => j.lock && showLock(j.lock));
  };
  $("btn-retract").onclick = () => post("/api/action", { action: "retract" });
  $("btn-disarm").onclick = () => post("/api/action", { action: "disarm" });
  $("btn-ack").onclick = () => acknowledge(hmi.alarms && hmi.alarms.top);
  $("btn-ack-all").onclick = () => acknowledge(null);
  $("btn-arm").onclick = () => {
    const ctrl = info.controller || "primary";
    const text = hmi.state === "FALLBACK"
      ? `Hand control back from the fallback to the ${ctrl} controller?`
      : `Touch down and hand control to the ${ctrl} controller? The roller is pressed onto the web.`;
    confirmThen("Arm", text, () => post("/api/action", { action: "arm", confirmed: true }));
  };
  $("btn-setpoint").onclick = () => {
    clearFieldError();
    const errs = [["sp-inner", checkField("sp-inner", "inner")], ["sp-outer", checkField("sp-outer", "outer")]]
      .filter(([, e]) => e);
    if (errs.length) {
      fieldError(errs.map(([, e]) => e).join("; "), errs.map(([id]) => id));
      setText("action-result", "set point refused: " + errs.map(([, e]) => e).join("; "));
      return;
    }
    const a = Number($("sp-inner").value), b = Number($("sp-outer").value);
    confirmThen("Set point", `Change the set points to ${a} N (inner) and ${b} N (outer)?`,
      () => post("/api/action", { action: "setpoint", inner_N: a, outer_N: b, confirmed: true })
        .then((j) => { if (j.error) fieldError(j.error); }));
  };
})();
