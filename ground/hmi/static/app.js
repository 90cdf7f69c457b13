// agc operator page: the UAV video with overlays, telemetry, waypoints and controls.
// Plain JS, no build step.  The server does every piece of geometry (pixel <-> ground,
// route pixels per frame); this page only draws what it is sent and sends clicks as
// (frame index, pixel), so the camera math exists once, in ground/core/clicks.py.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const params = new URLSearchParams(location.search);
  if (params.get("token")) sessionStorage.setItem("agc-token", params.get("token"));
  const token = sessionStorage.getItem("agc-token") || "";
  // One id per browser tab, kept over reloads: a reload gets its control seat back.
  let client = sessionStorage.getItem("agc-client");
  if (!client) {
    client = Array.from(crypto.getRandomValues(new Uint8Array(8)), (b) => b.toString(16).padStart(2, "0")).join("");
    sessionStorage.setItem("agc-client", client);
  }
  let confirmed = sessionStorage.getItem("agc-confirmed") === "1";

  // Figures for tests and the benchmark (read with page.evaluate).
  const stats = window.agcStats = { frames: 0, shown: 0, ugvFrames: 0, lastIndex: -1, sent: [],
                                    acks: {}, errors: [], connects: 0, t0: performance.now() };
  const canvas = $("uav"), ctx = canvas.getContext("2d");
  const ugvCanvas = $("ugvcam"), ugvCtx = ugvCanvas.getContext("2d");
  let ws = null, msgId = 0, you = false, held = false, authorised = false, state = null;
  let replay = null;   // the record's description when this is `agc replay --hmi`
  let frame = null, image = null, decoding = false, pending = null;
  let drag = null, press = null;

  const now = () => performance.timeOrigin + performance.now();
  const evTime = (ev) => performance.timeOrigin + ev.timeStamp;
  function say(text) { $("msg").textContent = text; }

  // ---------------------------------------------------------------- connection
  function connect() {
    const q = new URLSearchParams({ client });
    if (token) q.set("token", token);
    const proto = location.protocol === "https:" ? "wss" : "ws";
    ws = new WebSocket(`${proto}://${location.host}/ws?${q}`);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { stats.connects++; setBadge($("conn"), "connected", "on"); };
    // Counts since this connection opened (the server rates them per viewer).
    ws.counts0 = [stats.frames, stats.shown];
    ws.onclose = () => { setBadge($("conn"), "reconnecting…", "off"); you = false; updateControls(); setTimeout(connect, 500); };
    ws.onmessage = (ev) => {
      if (typeof ev.data === "string") onText(JSON.parse(ev.data));
      else onPacket(ev.data);
    };
  }

  function send(obj, t) {
    obj.id = ++msgId;
    obj.t_ms = t || now();
    stats.sent.push({ id: obj.id, type: obj.type, op: obj.op || null, t_ms: obj.t_ms });
    if (!ws || ws.readyState !== WebSocket.OPEN) { say("not connected"); return; }
    ws.send(JSON.stringify(obj));
  }
  const cmd = (op, extra, t) => send(Object.assign({ type: "cmd", op }, extra || {}), t);

  function onText(m) {
    if (m.type === "state") { state = window.agcState = m; renderState(); }
    else if (m.type === "hello") {
      authorised = m.authorised;
      replay = m.replay || null;
      if (replay) {
        document.body.classList.add("replay");
        $("replaybar").hidden = false;
        $("replayinfo").textContent = `${replay.record} · ${(replay.end - replay.start).toFixed(1)} s · ${replay.frames} frames` +
          (replay.truncated ? ` · TRUNCATED (${replay.truncated})` : "");
        document.title = "agc — replay";
        say("replay: waypoints, E-STOP and start/stop are disabled");
      } else if (!authorised) say("watching only: control needs the access token printed at start (the URL with ?token=…)");
      updateControls();
    } else if (m.type === "control") { you = m.you; held = m.held; $("control").dataset.viewers = m.viewers; updateControls(); }
    else if (m.type === "ack") { stats.acks[m.id] = m; if (m.op) say(`${m.op}: ok`); if (m.replay) renderReplay(m.replay); }
    else if (m.type === "error") { stats.errors.push(m); say(m.message); }
  }

  // ---------------------------------------------------------------- video
  function onPacket(buf) {
    const dv = new DataView(buf);
    const kind = dv.getUint8(0), n = dv.getUint32(1);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 5, n)));
    const jpeg = new Blob([new Uint8Array(buf, 5 + n)], { type: "image/jpeg" });
    if (kind === 1) {
      stats.frames++;
      // Latest only: while one frame decodes, a newer one replaces any waiting one.
      if (decoding) { pending = [header, jpeg]; return; }
      show(header, jpeg);
    } else if (kind === 2) {
      stats.ugvFrames++;
      createImageBitmap(jpeg).then((bmp) => {
        $("ugvfig").hidden = false;
        if (ugvCanvas.width !== header.w) { ugvCanvas.width = header.w; ugvCanvas.height = header.h; }
        ugvCtx.drawImage(bmp, 0, 0);
        bmp.close();
      }).catch(() => {});
    }
  }

  async function show(header, jpeg) {
    decoding = true;
    try {
      const bmp = await createImageBitmap(jpeg);
      if (image) image.close();
      image = bmp;
      frame = header;
      if (canvas.width !== header.w || canvas.height !== header.h) { canvas.width = header.w; canvas.height = header.h; }
      stats.shown++;
      stats.lastIndex = header.index;
      stats.frame = header;
      draw();
    } catch (e) { /* a broken JPEG: wait for the next one */ }
    decoding = false;
    if (pending) { const p = pending; pending = null; show(p[0], p[1]); }
  }

  function circle(x, y, r, stroke, fill, width) {
    ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = width || 2; ctx.stroke(); }
  }

  function draw() {
    if (!image || !frame) return;
    const f = frame, s = Math.max(1, f.w / 640);
    ctx.drawImage(image, 0, 0);
    // Image centre: where the servo wants the UGV.
    ctx.strokeStyle = "rgba(255,255,255,.7)"; ctx.lineWidth = s;
    ctx.beginPath();
    ctx.moveTo(f.cx - 12 * s, f.cy); ctx.lineTo(f.cx + 12 * s, f.cy);
    ctx.moveTo(f.cx, f.cy - 12 * s); ctx.lineTo(f.cx, f.cy + 12 * s);
    ctx.stroke();
    // Route and waypoints (pixels computed by the server for this very frame).
    const route = f.route.slice();
    if (drag && drag.index < route.length) route[drag.index] = [drag.u, drag.v];
    ctx.setLineDash([6 * s, 6 * s]); ctx.strokeStyle = "rgba(255,212,0,.8)"; ctx.lineWidth = 2 * s;
    ctx.beginPath();
    let started = false;
    route.forEach((p, i) => {
      if (!p || (f.active !== null && i < f.active)) { started = false; return; }
      if (!started) { ctx.moveTo(p[0], p[1]); started = true; } else ctx.lineTo(p[0], p[1]);
    });
    ctx.stroke(); ctx.setLineDash([]);
    if (f.rc && f.active !== null && route[f.active]) {
      ctx.strokeStyle = "rgba(255,212,0,.9)"; ctx.beginPath();
      ctx.moveTo(f.rc[0], f.rc[1]); ctx.lineTo(route[f.active][0], route[f.active][1]); ctx.stroke();
    }
    ctx.font = `${Math.round(12 * s)}px sans-serif`; ctx.textAlign = "center"; ctx.textBaseline = "middle";
    route.forEach((p, i) => {
      if (!p) return;
      const active = i === f.active, done = f.active !== null ? i < f.active : true;
      circle(p[0], p[1], (active ? 11 : 8) * s, "#000", active ? "#ffd400" : (done ? "#6a8" : "#fff"), 1.5 * s);
      ctx.fillStyle = "#000"; ctx.fillText(String(i + 1), p[0], p[1] + 0.5);
    });
    // Markers and heading.
    if (f.rc) circle(f.rc[0], f.rc[1], 9 * s, "#ff3030", null, 2.5 * s);
    if (f.rh) circle(f.rh[0], f.rh[1], 9 * s, "#30a0ff", null, 2.5 * s);
    if (f.rc && f.rh) {
      const dx = f.rh[0] - f.rc[0], dy = f.rh[1] - f.rc[1], n = Math.hypot(dx, dy) || 1;
      const ex = f.rc[0] + dx / n * 60 * s, ey = f.rc[1] + dy / n * 60 * s;
      ctx.strokeStyle = "#0f0"; ctx.lineWidth = 3 * s; ctx.beginPath();
      ctx.moveTo(f.rc[0], f.rc[1]); ctx.lineTo(ex, ey);
      const a = Math.atan2(dy, dx);
      ctx.lineTo(ex - 10 * s * Math.cos(a - 0.5), ey - 10 * s * Math.sin(a - 0.5));
      ctx.moveTo(ex, ey); ctx.lineTo(ex - 10 * s * Math.cos(a + 0.5), ey - 10 * s * Math.sin(a + 0.5));
      ctx.stroke();
    }
    // d and alpha.
    ctx.textAlign = "left"; ctx.textBaseline = "top"; ctx.font = `bold ${Math.round(14 * s)}px monospace`;
    const dTxt = f.d === null ? "d —" : `d ${f.d.toFixed(2)} m`;
    const aTxt = f.alpha === null ? "α —" : `α ${(f.alpha * 180 / Math.PI).toFixed(1)}°`;
    ctx.fillStyle = "rgba(0,0,0,.55)"; ctx.fillRect(4 * s, (f.h - 26 * s), 230 * s, 22 * s);
    ctx.fillStyle = "#fff"; ctx.fillText(`${dTxt}   ${aTxt}`, 10 * s, f.h - 23 * s);
    const tracking = state && state.phase === "track";
    $("banner").hidden = !(f.lost && tracking && state.hold !== "estop");
  }

  // ---------------------------------------------------------------- clicks on the video
  function toImage(ev) {
    const r = canvas.getBoundingClientRect();
    return [(ev.clientX - r.left) * canvas.width / r.width, (ev.clientY - r.top) * canvas.height / r.height];
  }
  function hit(p) {
    if (!frame) return -1;
    const tol = 14 * canvas.width / canvas.getBoundingClientRect().width;
    let best = -1, bestD = tol;
    frame.route.forEach((q, i) => {
      if (!q) return;
      const d = Math.hypot(q[0] - p[0], q[1] - p[1]);
      if (d <= bestD) { best = i; bestD = d; }
    });
    return best;
  }
  canvas.addEventListener("mousedown", (ev) => {
    if (ev.button !== 0 || !frame) return;
    const p = toImage(ev), i = hit(p);
    if (i >= 0) drag = { index: i, u: p[0], v: p[1], u0: p[0], v0: p[1] };
    else press = { u: p[0], v: p[1], frame: frame.index };
  });
  canvas.addEventListener("mousemove", (ev) => {
    if (!drag) return;
    const p = toImage(ev); drag.u = p[0]; drag.v = p[1]; draw();
  });
  window.addEventListener("mouseup", (ev) => {
    if (ev.button !== 0) return;
    const t = evTime(ev);
    if (drag) {
      const d = drag; drag = null;
      if (Math.hypot(d.u - d.u0, d.v - d.v0) > 3 && frame) {
        if (!you) { say("take control to edit the route"); draw(); return; }
        cmd("move", { index: d.index, frame: frame.index, u: d.u, v: d.v }, t);
      }
      draw();
      return;
    }
    if (!press || ev.target !== canvas) { press = null; return; }
    const p = press; press = null;
    if (replay) { say("replay: waypoints cannot be added"); return; }
    if (!you) { say("take control to add waypoints"); return; }
    const go = (tt) => cmd("add", { frame: p.frame, u: p.u, v: p.v }, tt);
    if (confirmed) { go(t); return; }
    $("confirm").hidden = false;
    $("confirm-yes").onclick = (e) => {
      $("confirm").hidden = true; confirmed = true; sessionStorage.setItem("agc-confirmed", "1"); go(evTime(e));
    };
    $("confirm-no").onclick = () => { $("confirm").hidden = true; say("waypoint not added"); };
  });
  canvas.addEventListener("contextmenu", (ev) => {
    ev.preventDefault();
    const i = hit(toImage(ev));
    if (i < 0) return;
    if (!you) { say("take control to edit the route"); return; }
    cmd("delete", { index: i }, evTime(ev));
  });

  // ---------------------------------------------------------------- buttons and keys
  function estop(t) { if (replay) { say("replay: there is no vehicle to stop"); return; } cmd("estop", {}, t); }
  function renderReplay(r) {
    $("rp-play").textContent = r.ended ? "ended" : (r.playing ? "Pause" : "Play");
    $("rp-play").disabled = !!r.ended;
    const sel = $("rp-speed");
    if (document.activeElement !== sel && Number(sel.value) !== r.speed) {
      if (![...sel.options].some((o) => Number(o.value) === r.speed)) sel.add(new Option(`${r.speed}×`, String(r.speed)));
      sel.value = String(r.speed);
    }
  }
  $("rp-play").addEventListener("click", () => {
    const playing = state && state.replay ? state.replay.playing : true;
    send({ type: "replay", op: playing ? "pause" : "play" });
  });
  $("rp-speed").addEventListener("change", () => send({ type: "replay", op: "speed", speed: Number($("rp-speed").value) }));
  $("estop").addEventListener("click", (ev) => estop(evTime(ev)));
  $("release").addEventListener("click", (ev) => cmd("release", {}, evTime(ev)));
  document.querySelectorAll("#buttons button").forEach((b) => {
    b.addEventListener("click", (ev) => { cmd(b.dataset.op, {}, evTime(ev)); b.blur(); });
  });
  // Space is the E-STOP everywhere on the page; it must never also press a focused button.
  document.addEventListener("keydown", (ev) => {
    if (ev.code !== "Space" && ev.key !== " ") return;
    ev.preventDefault();
    if (!ev.repeat) estop(evTime(ev));
  }, true);
  document.addEventListener("keyup", (ev) => { if (ev.code === "Space" || ev.key === " ") ev.preventDefault(); }, true);
  $("take").addEventListener("click", () => {
    if (held && !you && !window.confirm("Another viewer holds control. Take it over?")) return;
    send({ type: "take" });
  });
  $("drop").addEventListener("click", () => send({ type: "drop" }));

  // ---------------------------------------------------------------- panels
  function setBadge(el, text, cls) { el.textContent = text; el.className = "badge " + (cls || ""); }
  function updateControls() {
    setBadge($("control"), you ? "you have control" : (held ? "another viewer has control" : "watching"), you ? "you" : "");
    $("take").hidden = you; $("drop").hidden = !you;
    $("take").disabled = !authorised || !!replay;
    $("estop").disabled = !authorised || !!replay;
    const estopped = state && state.hold === "estop";
    document.querySelectorAll("#buttons button").forEach((b) => { b.disabled = !you || !!replay || !!(state && state.ended); });
    if (replay) setBadge($("control"), "replay (read-only)", "");
    $("release").hidden = !estopped; $("release").disabled = !you;
    renderRoute();
  }
  const fmt = (v, d, unit) => (v === null || v === undefined ? "—" : (typeof v === "number" ? v.toFixed(d) : String(v)) + (unit || ""));
  function renderRoute() {
    const ol = $("wplist"); ol.textContent = "";
    if (!state) return;
    state.route.forEach((w, i) => {
      const li = document.createElement("li");
      li.className = w.status;
      li.textContent = `(${w.x.toFixed(2)}, ${w.y.toFixed(2)}) m — ${w.status}`;
      if (you) {
        const b = document.createElement("button"); b.type = "button"; b.textContent = "delete";
        b.addEventListener("click", (ev) => cmd("delete", { index: i }, evTime(ev)));
        li.appendChild(b);
      }
      ol.appendChild(li);
    });
    if (!state.route.length) { const li = document.createElement("li"); li.textContent = "no waypoint yet: click the video"; ol.appendChild(li); }
  }
  function renderState() {
    const s = state;
    if (s.replay) renderReplay(s.replay);
    let phase = s.phase + (s.hold ? ` · ${s.hold}` : "") + (s.uav_task ? ` · ${s.uav_task}` : "");
    setBadge($("phase"), phase, s.hold === "estop" ? "off" : "");
    $("estopbanner").hidden = s.hold !== "estop";
    $("ended").hidden = !s.ended; if (s.ended) $("ended").textContent = `session ended: ${s.reason || ""}`;
    const u = s.ugv, a = s.uav, v = s.video, r = u.rates || {};
    const rejects = Object.entries(u.rejects || {}).map(([k, n]) => `${k} ${n}`).join(", ") || "none";
    const rows = [
      ["phase", phase], ["waypoint", s.route.length ? `${Math.min(s.wp_index + 1, s.route.length)}/${s.route.length} (reached ${s.reached})` : "none"],
      ["d", fmt(s.d, 2, " m")], ["alpha", s.alpha === null ? "—" : (s.alpha * 180 / Math.PI).toFixed(1) + "°"],
      ["UGV state", fmt(u.state)], ["wheels L / R", `${fmt(u.left, 3)} / ${fmt(u.right, 3)} m/s`],
      ["UGV link", `SETPOINT ${fmt(r.tx_SETPOINT, 0)}/s · STOP ${fmt(r.tx_STOP, 0)}/s · TELEMETRY ${fmt(r.rx_TELEMETRY, 1)}/s`],
      ["link rejects", rejects],
      ["UAV mode", fmt(a.mode)], ["armed", fmt(a.armed)], ["battery", fmt(a.battery)],
      ["attitude r/p/y", `${fmt(a.roll_deg, 1)}° / ${fmt(a.pitch_deg, 1)}° / ${fmt(a.yaw_deg, 1)}°`],
      ["altitude", fmt(a.altitude, 2, " m")],
      ["video", `${fmt(v.fps, 1)} fps · latency ${fmt(v.latency_ms, 0)} ms · shown here ${stats.shown}`],
      ["viewers", s.control ? `${s.control.viewers}` + (s.control.slowest_fps != null ? ` · slowest draws ${fmt(s.control.slowest_fps, 1)} fps` : "") : "—"],
    ];
    const tb = $("telemetry").tBodies[0]; tb.textContent = "";
    for (const [k, val] of rows) {
      const tr = tb.insertRow(); tr.insertCell().textContent = k; tr.insertCell().textContent = val;
    }
    updateControls();
  }

  // Every second: what this browser received and drew, so the server knows each
  // viewer's real frame rate (a slow viewer skips frames; nobody waits for it).
  setInterval(() => {
    if (!ws || ws.readyState !== WebSocket.OPEN) return;
    const c0 = ws.counts0 || [0, 0];
    ws.send(JSON.stringify({ type: "stats", frames: stats.frames - c0[0], shown: stats.shown - c0[1] }));
  }, 1000);

  connect();
})();
