// flexmpc HMI page: one WebSocket for the live frames, POST for the actions, uPlot charts.
"use strict";
(function () {
  const WINDOW_S = 30;
  const $ = (id) => document.getElementById(id);
  const hmi = (window.hmi = { updates: 0, rate: 0, draws: 0, drawMs: 0, client: null, holder: null, last: null, frames: [] });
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
  let info = {}, spRange = [0, 30], state = "—";
  const tr = { t: [], fi: [], fo: [], ri: [], ro: [], ui: [], uo: [] };
  let dirty = false;

  // ------------------------------------------------------------------------- charts
  function mkChart(el, series, yLabel) {
    const opts = {
      width: el.clientWidth || 800, height: 250, pxAlign: 0,
      scales: { x: { time: false } },
      axes: [
        { stroke: "#8b97a6", grid: { stroke: "#2b3340" }, ticks: { stroke: "#2b3340" }, label: "run time, s" },
        { stroke: "#8b97a6", grid: { stroke: "#2b3340" }, ticks: { stroke: "#2b3340" }, label: yLabel },
      ],
      legend: { live: false },
      cursor: { drag: { x: false, y: false } },
      series: [{ label: "t, s" }].concat(series),
    };
    return new uPlot(opts, [[], ...series.map(() => [])], el);
  }
  const cForce = mkChart($("chart-force"), [
    { label: "inner", stroke: "#4fa3ff", width: 1.5 },
    { label: "outer", stroke: "#ffb347", width: 1.5 },
    { label: "set point inner", stroke: "#9cc9ff", width: 1, dash: [6, 4] },
    { label: "set point outer", stroke: "#ffd699", width: 1, dash: [6, 4] },
  ], "force, N");
  const cCmd = mkChart($("chart-command"), [
    { label: "inner", stroke: "#4fa3ff", width: 1.5 },
    { label: "outer", stroke: "#ffb347", width: 1.5 },
  ], "command, V");
  function resize() {
    for (const [c, id] of [[cForce, "chart-force"], [cCmd, "chart-command"]]) {
      c.setSize({ width: $(id).clientWidth, height: 250 });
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
  function fmtTime(s) {
    return new Date(s * 1000).toLocaleTimeString([], { hour12: false });
  }
  function setText(id, text) { const el = $(id); if (el.textContent !== text) el.textContent = text; }

  function showNow(m) {
    const n = m.now;
    if (n) {
      setText("force-inner-N", fmt(n.force_inner_N, 2));
      setText("force-outer-N", fmt(n.force_outer_N, 2));
      setText("setpoint-inner-N", fmt(n.ref_inner_N, 2));
      setText("setpoint-outer-N", fmt(n.ref_outer_N, 2));
      setText("command-inner-V", fmt(n.u_inner_V, 3));
      setText("command-outer-V", fmt(n.u_outer_V, 3));
      setText("run-time", "t = " + fmt(n.time_s, 1) + " s");
      setText("source", "command: " + n.source + (n.status !== "-" ? " · " + n.status : ""));
      if (n.state !== state) {
        state = n.state;
        const el = $("supervisor-state");
        el.textContent = state;
        el.className = "state state-" + state;
      }
    }
    if (m.rmse_N) { setText("rmse-inner-N", fmt(m.rmse_N[0], 3)); setText("rmse-outer-N", fmt(m.rmse_N[1], 3)); }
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
    if (m.lock) showLock(m.lock);
    if (m.clients !== undefined) setText("viewers", m.clients + (m.clients === 1 ? " page" : " pages"));
    if (m.ended) { setText("connection", "run ended"); $("connection").className = "pill pill-off"; }
  }

  function showLock(lock) {
    hmi.holder = lock.holder;
    const mine = lock.holder && lock.holder === hmi.client;
    const el = $("lock-status");
    el.textContent = lock.holder ? (mine ? "you hold control" : "control: " + lock.source) : "control: free";
    el.className = "pill" + (mine ? " pill-mine" : "");
    $("btn-lock").textContent = mine ? "Release control" : "Take control";
    $("btn-lock").disabled = !!(lock.holder && !mine);
    for (const id of ["btn-arm", "btn-disarm", "btn-setpoint"]) $(id).disabled = !mine;
    setText("lock-note", mine ? "You control this run. Others watch."
      : lock.holder ? "Watching: " + lock.source + " holds control." : "Watching. Take control to arm, disarm or change set points.");
  }

  function showInfo(h) {
    info = h.info || {};
    spRange = h.setpoint_range_N || spRange;
    setText("sp-range", `allowed ${spRange[0]} to ${spRange[1]} N`);
    for (const id of ["sp-inner", "sp-outer"]) { $(id).min = spRange[0]; $(id).max = spRange[1]; }
    const m = info.model || {};
    const rows = [
      ["controller", (info.controller || "—") + (info.fallback ? " (fallback " + info.fallback + ")" : "")],
      ["machine", info.machine || "—"],
      ["period", info.period_s ? fmt(1000 * info.period_s, 1) + " ms" : "—"],
      ["model", m.file ? m.file.split("/").pop() : "none"],
      ["box, V", m.box_V ? m.box_V.map((r) => r.map((v) => fmt(v, 2)).join("…")).join(" / ") : "—"],
      ["force range, N", m.force_range_N ? m.force_range_N.map((r) => r.map((v) => fmt(v, 1)).join("…")).join(" / ") : "—"],
      ["retract, V", info.retract_V ? info.retract_V.join(" / ") : "—"],
      ["run log", info.log || "not written"],
    ];
    $("model").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td title="${v}">${v}</td></tr>`).join("");
  }

  function addEvent(e) {
    const li = document.createElement("li");
    const when = e.time_s !== undefined ? `${fmt(e.time_s, 2)} s` : fmtTime(e.wall_time);
    li.innerHTML = `<span class="t"></span><span class="m"></span>`;
    li.firstChild.textContent = when;
    let list;
    if (e.kind === "transition") {
      list = $("transitions");
      li.lastChild.textContent = e.from === e.to ? `${e.to}: ${e.cause}` : `${e.from} → ${e.to}: ${e.cause}`;
    } else {
      list = $("actions");
      if (e.kind === "ack") {
        li.lastChild.textContent = `${e.action} by ${e.source}: ${e.detail}`;
        li.lastChild.className = e.ok ? "ok" : "no";
        setText("action-result", `${e.action}: ${e.detail}`);
      } else if (e.kind === "request") {
        li.lastChild.textContent = `${e.action} requested by ${e.source}` +
          (e.detail && e.detail.inner_N !== undefined ? ` (${e.detail.inner_N} / ${e.detail.outer_N} N)` : "");
      } else {
        li.lastChild.textContent = e.detail || e.kind;
      }
    }
    li.dataset.kind = e.kind;
    list.prepend(li);
    while (list.children.length > 200) list.lastChild.remove();
  }

  // ---------------------------------------------------------------------- live channel
  let backoff = 250;
  function connect() {
    const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
    ws.onopen = () => {
      backoff = 250; $("connection").textContent = "live"; $("connection").className = "pill pill-on";
      ws.send(JSON.stringify({ type: "page", page: secret }));
    };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === "frame") {
        hmi.updates++; hmi.frames.push(performance.now()); hmi.last = m;
        addTrace(m.trace); showNow(m);
      } else if (m.type === "page") {
        hmi.client = m.page;
        showLock(m.lock);
      } else if (m.type === "hello") {
        for (const k in tr) tr[k].length = 0;
        $("transitions").innerHTML = ""; $("actions").innerHTML = "";
        showInfo(m); addTrace(m.trace); showNow(m);
        (m.events || []).forEach(addEvent);
        const n = m.now;
        if (n && $("sp-inner").value === "") { $("sp-inner").value = fmt(n.ref_inner_N, 1); $("sp-outer").value = fmt(n.ref_outer_N, 1); }
      } else if (m.type === "event") {
        addEvent(m.event);
      } else if (m.type === "lock") {
        showLock(m.lock); setText("viewers", m.clients + (m.clients === 1 ? " page" : " pages"));
      }
    };
    ws.onclose = () => {
      $("connection").textContent = "disconnected"; $("connection").className = "pill pill-off";
      hmi.client = null; showLock({ holder: hmi.holder, source: "" });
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
    const r = await fetch(path, {
      method: "POST", credentials: "same-origin",
      headers: { "Content-Type": "application/json", "X-HMI-Page": secret }, body: JSON.stringify(body),
    });
    const j = await r.json().catch(() => ({}));
    if (!r.ok) setText("action-result", (j.error || r.statusText));
    else if (j.queued) setText("action-result", (body.action || "action") + ": sent to the loop");
    return j;
  }
  function confirmThen(title, text, fn) {
    $("confirm-title").textContent = title; $("confirm-text").textContent = text;
    $("confirm").classList.remove("hidden");
    $("confirm-yes").onclick = () => { $("confirm").classList.add("hidden"); fn(); };
    $("confirm-no").onclick = () => { $("confirm").classList.add("hidden"); setText("action-result", title + ": cancelled"); };
  }
  $("btn-lock").onclick = () => post("/api/lock", { take: hmi.holder !== hmi.client }).then((j) => j.lock && showLock(j.lock));
  $("btn-retract").onclick = () => post("/api/action", { action: "retract" });
  $("btn-disarm").onclick = () => post("/api/action", { action: "disarm" });
  $("btn-arm").onclick = () => confirmThen("Arm", "Hand control to the " + (info.controller || "primary") +
    " controller? The roller is pressed onto the web.", () => post("/api/action", { action: "arm", confirmed: true }));
  $("btn-setpoint").onclick = () => {
    const a = parseFloat($("sp-inner").value), b = parseFloat($("sp-outer").value);
    if (!(a >= spRange[0] && a <= spRange[1] && b >= spRange[0] && b <= spRange[1])) {
      setText("action-result", `set points must lie in ${spRange[0]} to ${spRange[1]} N`);
      return;
    }
    confirmThen("Set point", `Change the set points to ${a} N (inner) and ${b} N (outer)?`,
      () => post("/api/action", { action: "setpoint", inner_N: a, outer_N: b, confirmed: true }));
  };
})();
