// mobipulator console page: plain JavaScript and SVG, no library, no build step.
// Everything it does goes through the documented JSON API (docs/console.md); the live state
// arrives over the WebSocket /api/live. Units on the wire are SI (m, rad); the goal's angle
// field shows degrees.
"use strict";

(function () {
  const SVGNS = "http://www.w3.org/2000/svg";
  const $ = (id) => document.getElementById(id);
  const params = new URLSearchParams(location.search);
  const token = params.get("token");
  const metricsOn = params.get("metrics") === "1";
  const client = (function () {
    let id = sessionStorage.getItem("mobipulator-console-client");
    if (!id) {
      id = "page-" + Math.random().toString(36).slice(2, 10);
      sessionStorage.setItem("mobipulator-console-client", id);
    }
    return id;
  })();

  const S = {
    status: null, live: null, plan: null, planVersion: -1, runVersion: -1,
    drag: null, checkBusy: false, checkNext: null, dragValid: null,
    history: [], estPath: [], selected: -1, tool: null, polyDraft: [], scrubT: null, playing: false,
    drawPending: false, cameraWanted: null, cameraLoading: false, cameraUrl: null,
  };
  // Measurements for the benchmark (benchmarks/console.py reads them).
  const M = { updates: 0, latencies: [], frames: [], lastFrame: null, pings: [] };
  window.__consoleMetrics = M;

  // -- the API ------------------------------------------------------------------------------
  async function api(method, path, body, raw) {
    const headers = { "X-Console-Client": client };
    if (token) headers["Authorization"] = "Bearer " + token;
    let data;
    if (body !== undefined) {
      if (raw) { data = body; headers["Content-Type"] = "application/toml"; }
      else { data = JSON.stringify(body); headers["Content-Type"] = "application/json"; }
    }
    const r = await fetch(path, { method, headers, body: data });
    let doc = null;
    try { doc = await r.json(); } catch (e) { doc = null; }
    if (!r.ok) {
      const text = (doc && doc.error) || (r.status + " " + r.statusText);
      showRefusal(text);
      const err = new Error(text); err.status = r.status; throw err;
    }
    refusal = null; // the request this page made last was taken
    if (doc && doc.type === "status") applyStatus(doc);
    return doc;
  }

  // A refused request's reason stays on the page for REFUSAL_MS (or until the next request is
  // taken), so that the live state arriving many times a second does not wipe it at once.
  const REFUSAL_MS = 8000;
  let refusal = null;
  function showRefusal(text) {
    refusal = { text, at: performance.now() };
    showMessage(text, true);
  }
  function showMessage(text, isError) {
    const m = $("message");
    m.textContent = text || "";
    m.classList.toggle("error", !!isError);
  }

  // -- geometry -----------------------------------------------------------------------------
  function compose(T, p) { // pose T applied to a point p of its frame
    const c = Math.cos(T[2]), s = Math.sin(T[2]);
    return [T[0] + c * p[0] - s * p[1], T[1] + s * p[0] + c * p[1]];
  }
  function rectCorners(T, size) {
    const hx = size[0] / 2, hy = size[1] / 2;
    return [[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]].map((p) => compose(T, p));
  }
  const pts = (P) => P.map((p) => p[0].toFixed(5) + "," + p[1].toFixed(5)).join(" ");
  function el(tag, attrs, parent) {
    const e = document.createElementNS(SVGNS, tag);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }
  function toDesk(evt) { // client pixels -> desk metres
    const m = $("world-layer").getScreenCTM().inverse();
    const p = new DOMPoint(evt.clientX, evt.clientY).matrixTransform(m);
    return [p.x, p.y];
  }
  const wrap = (a) => Math.atan2(Math.sin(a), Math.cos(a));

  // -- drawing ------------------------------------------------------------------------------
  function drawRobot(g, T, scene, surfaces) {
    while (g.firstChild) g.removeChild(g.firstChild);
    if (!T || !scene) return;
    const r = scene.robot;
    el("polygon", { class: "robot-body", points: pts(r.footprint.map((p) => compose(T, p))) }, g);
    r.wheels.forEach((w, i) => {
      const Tw = [...compose(T, w), T[2]];
      const cls = surfaces && surfaces[i] ? "wheel on-" + surfaces[i] : "wheel";
      el("polygon", { class: cls, points: pts(rectCorners(Tw, [2 * r.wheel_radius, r.wheel_width])) }, g);
    });
    const nose = compose(T, [r.half_length + r.wheel_radius, 0]);
    el("line", { class: "nose", x1: T[0], y1: T[1], x2: nose[0], y2: nose[1] }, g);
  }

  function drawScene() {
    const st = S.status; if (!st || !st.scene) return;
    const sc = st.scene, W = sc.desk[0], D = sc.desk[1], pad = 0.03 * Math.max(W, D);
    const svg = $("desk");
    svg.setAttribute("viewBox", [-pad, -pad, W + 2 * pad, D + 2 * pad].join(" "));
    $("world-layer").setAttribute("transform", "matrix(1 0 0 -1 0 " + D + ")");
    const desk = $("desk-rect");
    desk.setAttribute("x", 0); desk.setAttribute("y", 0);
    desk.setAttribute("width", W); desk.setAttribute("height", D);
    const obs = $("obstacles");
    while (obs.firstChild) obs.removeChild(obs.firstChild);
    sc.obstacles.forEach((P, i) => {
      const o = el("polygon", { class: "obstacle" + (i === S.selected ? " selected" : ""),
        points: pts(P), "data-index": i, "data-testid": "obstacle-" + i }, obs);
      o.addEventListener("pointerdown", (e) => startObstacleDrag(e, i));
    });
    drawStarts();
  }

  function drawStarts() {
    const st = S.status; if (!st || !st.scene) return;
    const sc = st.scene;
    const busy = ["planning", "running", "stopping"].includes(st.status);
    const ss = S.drag && S.drag.target === "sheet_start" ? S.drag.pose : st.sheet_start;
    $("start-sheet").setAttribute("points", ss ? pts(rectCorners(ss, sc.sheet_size)) : "");
    const rs = S.drag && S.drag.target === "robot_start" ? S.drag.pose : st.robot_start;
    const g = $("start-robot");
    const showStart = st.world === "sim" && !busy && !["running", "done", "stopped", "failed"].includes(st.status);
    drawRobot(g, showStart ? rs : null, sc, S.drag || !S.live ? null : S.live.surfaces);
    $("live-robot").style.display = showStart ? "none" : "";
    const startInvalid = S.drag && S.drag.target !== "goal" ? S.dragValid === false
      : (!st.valid && st.key && st.key.startsWith("robot"));
    g.classList.toggle("invalid", !!startInvalid);
    drawGoal();
  }

  function drawGoal() {
    const st = S.status; if (!st || !st.scene) return;
    const goal = S.drag && S.drag.target === "goal" ? S.drag.pose : st.goal;
    const poly = $("goal-sheet"), arrow = $("goal-arrow");
    if (!goal) { poly.setAttribute("points", ""); return; }
    poly.setAttribute("points", pts(rectCorners(goal, st.scene.sheet_size)));
    const tip = compose(goal, [st.scene.sheet_size[0] * 0.35, 0]);
    arrow.setAttribute("x1", goal[0]); arrow.setAttribute("y1", goal[1]);
    arrow.setAttribute("x2", tip[0]); arrow.setAttribute("y2", tip[1]);
    const invalid = S.drag && S.drag.target === "goal" ? S.dragValid === false : !st.valid;
    poly.classList.toggle("invalid", invalid);
    arrow.classList.toggle("invalid", invalid);
    poly.setAttribute("data-valid", invalid ? "false" : "true");
  }

  function drawLive() {
    const st = S.status, lv = S.live;
    if (!st || !st.scene || !lv) return;
    $("live-sheet").setAttribute("points", lv.sheet ? pts(rectCorners(lv.sheet, st.scene.sheet_size)) : "");
    drawRobot($("live-robot"), lv.robot, st.scene, lv.surfaces);
    const seen = $("seen-layer");
    while (seen.firstChild) seen.removeChild(seen.firstChild);
    if (lv.seen && ["running", "stopping"].includes(st.status)) {
      if (lv.seen.sheet) el("polygon", { class: "seen", points: pts(rectCorners(lv.seen.sheet, st.scene.sheet_size)) }, seen);
      if (lv.seen.robot) el("polygon", { class: "seen", points: pts(st.scene.robot.footprint.map((p) => compose(lv.seen.robot, p))) }, seen);
    }
    const w = lv.wheel_speeds.map((v) => v.toFixed(2)).join(", ");
    $("live-text").textContent = "t " + lv.t_world.toFixed(2) + " s  wheels [" + w + "] rad/s" +
      (lv.slip ? "  slip max " + (1000 * Math.max(...lv.slip)).toFixed(1) + " mm/s" : "");
    if (lv.estimate && ["running", "stopping"].includes(st.status)) drawLiveEstimate(lv);
    drawDrive(lv.drive);
    drawCamera(lv.camera);
    drawCharts();
  }

  // Open loop on the robot: the plan's progress, the board's STATUS, and whose poses are drawn
  // (without a camera the planned ones: the drawing is then not a measurement).
  function drawDrive(d) {
    const box = $("drive-info"), svg = $("desk");
    svg.classList.toggle("planned-poses", !!d && d.poses === "planned");
    if (!d) { box.textContent = ""; return; }
    const b = d.board;
    box.textContent = "plan: segment " + (d.segment + 1) + " of " + d.segments +
      (d.label ? " (" + d.label + ")" : "") + ", " + d.elapsed_s.toFixed(2) + " of " + d.total_s.toFixed(2) + " s" +
      (b ? "; board: " + b.state + ", t " + (b.time_ms / 1000).toFixed(2) + " s, pulses [" + b.pulse_us.join(", ") +
        "] us, queue " + b.queue_depth : "") +
      (d.poses === "planned" ? "; poses drawn: planned, not measured (no camera)" : "; poses drawn: the camera's");
  }

  // The camera's latest frame, rectified onto the desk by the server (GET /api/camera/frame.jpg
  // covers the desk rectangle exactly, its top row along the desk's far edge), under the
  // drawing; the tags the tracker found and the sheet's edge points over it (desk metres).
  function drawCamera(cam) {
    const img = $("camera-frame"), g = $("camera-layer"), st = S.status, svg = $("desk");
    if (!cam || !st || !st.scene) {
      img.setAttribute("hidden", ""); svg.classList.remove("has-camera");
      while (g.firstChild) g.removeChild(g.firstChild);
      $("camera-info").textContent = "";
      return;
    }
    const D = st.scene.desk[1];
    img.setAttribute("x", 0); img.setAttribute("y", 0);
    img.setAttribute("width", st.scene.desk[0]); img.setAttribute("height", D);
    img.setAttribute("transform", "matrix(1 0 0 -1 0 " + D + ")"); // image rows run down: y = D first
    if (cam.placed && cam.frame !== S.cameraWanted) fetchCameraFrame(cam.frame);
    if (g.getAttribute("data-frame") !== String(cam.frame)) {
      while (g.firstChild) g.removeChild(g.firstChild);
      g.setAttribute("data-frame", cam.frame);
      cam.tags.forEach((t) => el("polygon", { class: "cam-tag role-" + t.role, points: pts(t.corners),
        "data-tag": t.id }, g));
      cam.outline.forEach((p) => el("circle", { class: "cam-edge", cx: p[0], cy: p[1], r: 0.0012 }, g));
    }
    $("camera-info").textContent = "camera: " + (cam.fps ? cam.fps.toFixed(1) + " fps" : "-- fps") +
      (cam.latency_s != null ? ", latency " + (1000 * cam.latency_s).toFixed(0) + " ms" : "") +
      ", frame " + cam.frame + (cam.reason ? "; " + cam.reason : "");
  }

  // One request at a time; the frame asked for last wins (frames are throttled by the server).
  async function fetchCameraFrame(n) {
    S.cameraWanted = n;
    if (S.cameraLoading) return;
    S.cameraLoading = true;
    try {
      while (true) {
        const want = S.cameraWanted;
        const headers = token ? { Authorization: "Bearer " + token } : {};
        const r = await fetch("/api/camera/frame.jpg?frame=" + want + "&client=" + encodeURIComponent(client), { headers });
        if (r.ok) {
          const url = URL.createObjectURL(await r.blob());
          const img = $("camera-frame"), old = S.cameraUrl;
          img.setAttribute("href", url);
          img.setAttribute("data-frame", r.headers.get("X-Camera-Frame"));
          img.removeAttribute("hidden");
          $("desk").classList.add("has-camera");
          S.cameraUrl = url;
          if (old) URL.revokeObjectURL(old);
        }
        if (S.cameraWanted === want) break;
      }
    } catch (e) { /* the next frame tries again */ }
    S.cameraLoading = false;
  }

  // The executor's estimate: its sheet path and the 2-sigma ellipse of the sheet's position;
  // live (each step of a closed-loop run, with the estimated sheet) or of the run that ended.
  function drawEstimate(est, live) {
    const g = $("estimate-layer");
    while (g.firstChild) g.removeChild(g.firstChild);
    g.setAttribute("data-live", live ? "true" : "false");
    if (!est) return;
    el("polyline", { class: "estimate-path", points: pts(est.sheet), "data-testid": "estimate-path" }, g);
    if (live && est.now && S.status && S.status.scene) {
      el("polygon", { class: "estimate-sheet", "data-testid": "estimate-sheet",
        points: pts(rectCorners(est.now, S.status.scene.sheet_size)) }, g);
    }
    const e = est.ellipse, deg = e.angle * 180 / Math.PI;
    el("ellipse", { class: "estimate-ellipse", cx: 0, cy: 0, rx: Math.max(e.radii[0], 1e-4),
      ry: Math.max(e.radii[1], 1e-4), "data-testid": "estimate-ellipse",
      "data-estimate": JSON.stringify({ time: est.time, ellipse: e }),
      transform: "translate(" + e.center[0] + " " + e.center[1] + ") rotate(" + deg + ")" }, g);
  }

  // A step's estimate during a run (the live state's): its sheet's path so far, drawn live.
  function drawLiveEstimate(lv) {
    const est = lv.estimate, path = S.estPath;
    if (!est) return;
    if (!path.length || path[path.length - 1].t < est.time) path.push({ t: est.time, p: est.sheet });
    if (path.length > 800) path.splice(0, path.length - 800);
    drawEstimate({ sheet: path.map((q) => q.p), now: est.sheet, time: est.time, ellipse: est.ellipse }, true);
  }

  function segClass(seg) {
    if (seg.mode === "null-space") return "p-null";
    const w = seg.wheel_speeds, hands = w[0] !== 0 || w[1] !== 0, feet = w[2] !== 0 || w[3] !== 0;
    if (hands && feet) return "p-both";
    return hands ? "p-hands" : "p-feet";
  }

  function drawPlan() {
    const g = $("plan-layer");
    while (g.firstChild) g.removeChild(g.firstChild);
    const pl = S.plan, st = S.status;
    const scrub = $("scrub"), play = $("play");
    if (!pl || !st || !st.scene) {
      scrub.disabled = true; play.disabled = true; $("scrub-ghost").setAttribute("hidden", "");
      $("scrub-time").textContent = ""; return;
    }
    g.setAttribute("data-plan-status", pl.status);
    const sm = pl.samples;
    // The tube around the plan (the executor plans again when the sheet leaves it).
    el("polyline", { class: "plan-tube", points: pts(sm.sheet), "stroke-width": 2 * st.tube_m,
      "data-testid": "plan-tube" }, g);
    let start = 0;
    for (let i = 1; i <= sm.t.length; i++) {
      if (i === sm.t.length || sm.segment[i] !== sm.segment[start]) {
        const seg = pl.segments[Math.min(sm.segment[start], pl.segments.length - 1)];
        const slice = (A) => A.slice(start, Math.min(i + 1, sm.t.length));
        const cls = segClass(seg);
        el("polyline", { class: "plan-path " + cls, points: pts(slice(sm.sheet)),
          "data-testid": "plan-segment" }, g);
        el("polyline", { class: "plan-robot " + cls, points: pts(slice(sm.robot)) }, g);
        start = i;
      }
    }
    pl.marks.forEach((m) => {
      const p = poseAt(m.time).sheet;
      const s = 0.006;
      const shape = m.kind === "switch"
        ? [[p[0], p[1] + s], [p[0] + s, p[1]], [p[0], p[1] - s], [p[0] - s, p[1]]]
        : [[p[0] - s, p[1] - s], [p[0] + s, p[1] - s], [p[0], p[1] + s]];
      el("polygon", { class: "mark-" + m.kind, points: pts(shape), "data-testid": "plan-" + m.kind }, g);
    });
    scrub.disabled = false; play.disabled = false;
    scrub.max = pl.duration_s; scrub.step = Math.max(pl.duration_s / 500, 0.01);
    drawScrub();
  }

  function poseAt(t) { // plan sample at time t (linear between samples)
    const sm = S.plan.samples, T = sm.t;
    let lo = 0, hi = T.length - 1;
    if (t <= T[0]) return { robot: sm.robot[0], sheet: sm.sheet[0] };
    if (t >= T[hi]) return { robot: sm.robot[hi], sheet: sm.sheet[hi] };
    while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (T[mid] <= t) lo = mid; else hi = mid; }
    const f = (t - T[lo]) / Math.max(T[hi] - T[lo], 1e-12);
    const mix = (a, b) => [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * wrap(b[2] - a[2])];
    return { robot: mix(sm.robot[lo], sm.robot[hi]), sheet: mix(sm.sheet[lo], sm.sheet[hi]) };
  }

  function drawScrub() {
    const g = $("scrub-ghost"), st = S.status;
    if (!S.plan || S.scrubT === null || !st) { g.setAttribute("hidden", ""); return; }
    g.removeAttribute("hidden");
    while (g.firstChild) g.removeChild(g.firstChild);
    const p = poseAt(S.scrubT);
    el("polygon", { class: "sheet", points: pts(rectCorners(p.sheet, st.scene.sheet_size)) }, g);
    const rg = el("g", {}, g);
    drawRobot(rg, p.robot, st.scene, null);
    $("scrub-time").textContent = S.scrubT.toFixed(2) + " / " + S.plan.duration_s.toFixed(2) + " s";
  }

  function drawCharts() {
    const colours = ["#ff7f0e", "#ffbb78", "#1f77b4", "#aec7e8"];
    chart($("wheel-chart"), S.history.map((h) => h.w), colours, "wheel speeds w1 w2 (hands) w3 w4 (feet), rad/s");
    chart($("slip-chart"), S.history.map((h) => (h.slip || [0, 0, 0, 0]).map((v) => 1000 * v)), colours, "wheel slip, mm/s");
  }

  function chart(canvas, rows, colours, label) {
    const ctx = canvas.getContext("2d"), W = canvas.width, H = canvas.height;
    ctx.clearRect(0, 0, W, H);
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
    ctx.fillStyle = "#666"; ctx.font = "10px sans-serif"; ctx.fillText(label, 4, 10);
    if (rows.length < 2) return;
    let m = 1e-6;
    rows.forEach((r) => r.forEach((v) => { m = Math.max(m, Math.abs(v)); }));
    ctx.strokeStyle = "#ddd"; ctx.beginPath(); ctx.moveTo(0, H / 2); ctx.lineTo(W, H / 2); ctx.stroke();
    for (let k = 0; k < 4; k++) {
      ctx.strokeStyle = colours[k]; ctx.beginPath();
      rows.forEach((r, i) => {
        const x = (i / (rows.length - 1)) * W, y = H / 2 - (r[k] / m) * (H / 2 - 4);
        if (i === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
      });
      ctx.stroke();
    }
    ctx.fillStyle = "#666"; ctx.fillText("±" + m.toFixed(2), W - 40, H - 4);
  }

  function requestDraw() {
    if (S.drawPending) return;
    S.drawPending = true;
    requestAnimationFrame(() => {
      S.drawPending = false;
      drawLive();
      if (S.live && S.live.t_server) {
        M.latencies.push(Date.now() - 1000 * S.live.t_server);
        if (M.latencies.length > 5000) M.latencies.shift();
      }
    });
  }

  if (metricsOn) { // every animation frame's length, for the benchmark
    const tick = (t) => {
      if (M.lastFrame !== null) { M.frames.push(t - M.lastFrame); if (M.frames.length > 20000) M.frames.shift(); }
      M.lastFrame = t; requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  // -- status -------------------------------------------------------------------------------
  function setField(id, v) {
    const f = $(id);
    if (document.activeElement === f) return; // the user is typing there
    f.value = v;
  }

  function applyStatus(st) {
    const prev = S.status;
    // An HTTP reply may arrive after a newer status pushed over the socket: keep the newer.
    if (prev && st.version < prev.version) return;
    S.status = st;
    const busy = ["planning", "running", "stopping"].includes(st.status);
    const rs = $("run-status");
    rs.textContent = st.status; rs.className = "badge " + st.status;
    $("scenario-name").textContent = st.name;
    $("world").textContent = st.world === "sim"
      ? "simulation: " + st.physics + (st.speed ? ", " + st.speed + "x" : ", as fast as it goes") + ", " + st.loop + " loop"
      : "robot, " + st.loop + " loop";
    if (st.goal) {
      setField("goal-x", st.goal[0].toFixed(4));
      setField("goal-y", st.goal[1].toFixed(4));
      setField("goal-theta", (st.goal[2] * 180 / Math.PI).toFixed(2));
    }
    if (st.scene) {
      setField("desk-w", st.scene.desk[0]); setField("desk-d", st.scene.desk[1]);
      setField("sheet-l", st.scene.sheet_size[0]); setField("sheet-w", st.scene.sheet_size[1]);
    }
    if (!S.drag) $("goal-reason").textContent = st.valid ? "" : st.reason;
    const mine = st.controller;
    $("control").textContent = mine ? "you have control" + (st.clients > 1 ? " (" + st.clients + " pages open)" : "")
      : st.controlled_by ? "watching: " + st.controlled_by + " has control" : "nobody has control";
    $("take-control").hidden = mine;
    $("plan-button").disabled = !mine || busy || !st.valid;
    $("go-button").disabled = !mine || busy || !st.valid;
    $("go-button").title = st.valid ? "" : st.reason;
    ["goal-x", "goal-y", "goal-theta", "desk-w", "desk-d", "sheet-l", "sheet-w", "upload", "place",
      "draw-rect", "draw-poly"].forEach((id) => { $(id).disabled = !mine || busy; });
    $("delete-obstacle").disabled = !mine || busy || S.selected < 0;
    const pr = $("progress");
    if (st.progress) {
      pr.hidden = false; pr.value = Math.min(st.progress.elapsed_s / st.progress.budget_s, 1);
    } else pr.hidden = true;
    const h = st.health;
    $("run-info").textContent = "planner " + st.planner + ", budget " + st.time_budget + " s" +
      (st.progress ? "; planning " + st.progress.elapsed_s.toFixed(1) + " s" : "") +
      (h ? "; link " + h.port + (h.resets ? ", " + h.resets + " board reset(s)" : "") +
        (h.camera === false ? "; no camera" :
          "; camera " + (h.camera_fps ? h.camera_fps.toFixed(1) + " fps" : "no frames")) +
        (h.camera_age_s != null ? ", last " + (1000 * h.camera_age_s).toFixed(0) + " ms ago" : "") +
        (h.sheet ? "; sheet by its " + h.sheet.source + (h.sheet.symmetry !== "none" ?
          ", heading known modulo a " + h.sheet.symmetry : "") : "") +
        (h.error ? "; " + h.error : "") : "");
    if (st.goal_error) {
      $("result").textContent = "goal error " + (1000 * st.goal_error[0]).toFixed(2) + " mm, " +
        (st.goal_error[1] * 180 / Math.PI).toFixed(2) + " deg" +
        (st.stop && st.stop.stopped_at_s != null ? "; stopped at " + st.stop.stopped_at_s.toFixed(2) + " s (asked at " + st.stop.requested_at_s.toFixed(2) + " s)" : "") +
        (st.stop && st.stop.confirmed_ms != null ? "; STOP confirmed in " + st.stop.confirmed_ms.toFixed(0) + " ms" : "");
    } else $("result").textContent = "";
    const banner = st.message || (st.valid ? "" : st.reason);
    if (refusal && performance.now() - refusal.at < REFUSAL_MS) showMessage(refusal.text, true);
    else showMessage(banner, st.status === "failed" || (!st.valid && !busy));
    const log = $("event-log");
    log.textContent = "";
    st.log.slice(-50).forEach((e) => {
      const li = document.createElement("li");
      li.textContent = (e.world_time != null ? e.world_time.toFixed(2) + " s " : "") + e.kind + ": " + e.text;
      log.appendChild(li);
    });
    log.scrollTop = log.scrollHeight;
    $("run-log").hidden = st.run_version === 0 || busy;
    $("run-log-mcap").hidden = st.run_version === 0 || busy;
    $("run-replay").hidden = st.run_version === 0 || busy;
    if (!prev || JSON.stringify(prev.scene) !== JSON.stringify(st.scene)) drawScene();
    else drawStarts();
    if (st.run_version !== S.runVersion) {
      S.runVersion = st.run_version;
      if (st.has_estimate) api("GET", "/api/run/estimate").then(drawEstimate).catch(() => {});
      else drawEstimate(null);
    }
    if (st.status === "planning" || (st.status === "running" && !S.estPath.length)) drawEstimate(null);
    if (st.plan_version !== S.planVersion) {
      S.planVersion = st.plan_version;
      if (st.has_plan) fetchPlan();
      else { S.plan = null; S.scrubT = null; drawPlan(); }
    }
    if (st.status === "running" && (!prev || prev.status !== "running")) {
      S.history = []; // a new run: fresh charts and estimate, no scrubbed ghost over the live robot
      S.estPath = []; drawEstimate(null);
      S.scrubT = null; S.playing = false; drawScrub();
    }
  }

  async function fetchPlan() {
    try {
      S.plan = await api("GET", "/api/plan");
    } catch (e) {
      S.plan = null;
    }
    S.scrubT = null;
    drawPlan();
  }

  // -- the live socket ----------------------------------------------------------------------
  function connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    let url = proto + "://" + location.host + "/api/live?client=" + encodeURIComponent(client);
    if (token) url += "&token=" + encodeURIComponent(token);
    const ws = new WebSocket(url);
    S.ws = ws;
    ws.onmessage = (ev) => {
      const doc = JSON.parse(ev.data);
      if (doc.type === "status") applyStatus(doc);
      else if (doc.type === "state") {
        M.updates += 1;
        S.live = doc;
        if (S.status && S.status.status === "running") {
          const h = S.history;
          if (h.length && doc.t_world < h[h.length - 1].t) h.length = 0;
          h.push({ t: doc.t_world, w: doc.wheel_speeds, slip: doc.slip });
          while (h.length > 2 && h[h.length - 1].t - h[0].t > 10) h.shift();
        }
        requestDraw();
      } else if (doc.type === "pong") {
        if (typeof doc.t === "number") M.pings.push(performance.now() - doc.t);
      } else if (doc.type === "error") showRefusal(doc.error);
    };
    if (metricsOn) { // the socket's round trip, the peer of the update latency
      const timer = setInterval(() => {
        if (ws.readyState > 1) { clearInterval(timer); return; }
        if (ws.readyState !== 1) return;  // still connecting
        ws.send(JSON.stringify({ type: "ping", t: performance.now() }));
      }, 250);
    }
    ws.onclose = (ev) => {
      if (ev.code === 4401) { showMessage("unauthorized: open the URL with its access token", true); return; }
      if (ev.code === 4403) { showMessage("this page's origin is not allowed", true); return; }
      showMessage("connection to the console lost; reconnecting...", true);
      setTimeout(connect, 1000);
    };
  }

  // -- the goal (and the starts) by hand ---------------------------------------------------
  // Drag the ghost to move it; press on the desk and drag to place it and set its heading (the
  // convention of RViz's 2D Goal Pose). While dragging, the server checks it (one request in
  // flight); on release the edit is sent.
  function current(target) {
    const st = S.status;
    return target === "goal" ? st.goal : target === "robot_start" ? st.robot_start : st.sheet_start;
  }
  function editable() {
    const st = S.status;
    return st && st.controller && !["planning", "running", "stopping"].includes(st.status);
  }

  function startMove(evt, target) {
    if (!editable() || S.tool) return;
    evt.stopPropagation(); evt.preventDefault();
    const p = toDesk(evt), pose = current(target).slice();
    S.drag = { kind: "move", target, pose, off: [pose[0] - p[0], pose[1] - p[1]], id: evt.pointerId };
    $("desk").setPointerCapture(evt.pointerId);
  }
  $("goal-sheet").addEventListener("pointerdown", (e) => startMove(e, "goal"));
  $("start-robot").addEventListener("pointerdown", (e) => startMove(e, "robot_start"));

  $("desk").addEventListener("pointerdown", (evt) => {
    if (!editable()) return;
    const p = toDesk(evt);
    if (S.tool === "rect") {
      S.drag = { kind: "rect", from: p, to: p, id: evt.pointerId };
    } else if (S.tool === "poly") {
      S.polyDraft.push(p); drawDraft(); return;
    } else {
      const target = $("place").value, old = current(target);
      S.drag = { kind: "pose", target, pose: [p[0], p[1], old ? old[2] : 0], from: p, id: evt.pointerId };
      if (S.selected >= 0) { S.selected = -1; drawScene(); }
    }
    $("desk").setPointerCapture(evt.pointerId);
    evt.preventDefault();
    onDrag();
  });

  $("desk").addEventListener("pointermove", (evt) => {
    const d = S.drag; if (!d || evt.pointerId !== d.id) return;
    const p = toDesk(evt);
    if (d.kind === "move") { d.pose[0] = p[0] + d.off[0]; d.pose[1] = p[1] + d.off[1]; }
    else if (d.kind === "pose") {
      const dx = p[0] - d.from[0], dy = p[1] - d.from[1];
      if (Math.hypot(dx, dy) > 0.005) d.pose[2] = Math.atan2(dy, dx);
    } else if (d.kind === "rect") { d.to = p; drawDraft(); return; }
    else if (d.kind === "obstacle") {
      d.dx = p[0] - d.from[0]; d.dy = p[1] - d.from[1];
      const P = S.status.scene.obstacles[d.index].map((q) => [q[0] + d.dx, q[1] + d.dy]);
      const o = document.querySelector('[data-index="' + d.index + '"]');
      if (o) o.setAttribute("points", pts(P));
      return;
    }
    onDrag();
  });

  function endDrag(evt) {
    const d = S.drag; if (!d || evt.pointerId !== d.id) return;
    S.drag = null;
    if (d.kind === "rect") { $("draft").setAttribute("hidden", ""); commitRect(d); return; }
    if (d.kind === "obstacle") { commitObstacleMove(d); return; }
    const edit = {}; edit[d.target] = d.pose;
    S.dragValid = null;
    api("POST", "/api/scenario", edit).catch(() => drawStarts());
  }
  $("desk").addEventListener("pointerup", endDrag);
  $("desk").addEventListener("pointercancel", endDrag);

  function onDrag() {
    const d = S.drag; if (!d || !d.pose) return;
    drawStarts();
    const edit = {}; edit[d.target] = d.pose.slice();
    if (d.target === "goal") {
      setField("goal-x", d.pose[0].toFixed(4)); setField("goal-y", d.pose[1].toFixed(4));
      setField("goal-theta", (d.pose[2] * 180 / Math.PI).toFixed(2));
    }
    S.checkNext = edit;
    pumpCheck();
  }

  async function pumpCheck() {
    if (S.checkBusy || !S.checkNext) return;
    const edit = S.checkNext; S.checkNext = null; S.checkBusy = true;
    try {
      const v = await api("POST", "/api/check", edit);
      if (S.drag) {
        S.dragValid = v.valid;
        $("goal-reason").textContent = v.valid ? "" : v.reason;
        drawStarts();
      }
    } catch (e) { /* shown by api() */ }
    S.checkBusy = false;
    if (S.checkNext) pumpCheck();
  }

  // -- numeric fields -----------------------------------------------------------------------
  function numberOf(id) {
    const v = parseFloat($(id).value);
    return Number.isFinite(v) ? v : null;
  }
  function goalFromFields() {
    // A field the user did not change keeps the goal's exact value (the fields show it rounded).
    const g = S.status.goal;
    const shown = [g[0].toFixed(4), g[1].toFixed(4), (g[2] * 180 / Math.PI).toFixed(2)];
    const v = ["goal-x", "goal-y", "goal-theta"].map((id, i) => $(id).value === shown[i] ? null : numberOf(id));
    if (["goal-x", "goal-y", "goal-theta"].some((id, i) => v[i] === null && $(id).value !== shown[i])) {
      showRefusal("the goal needs three numbers"); return;
    }
    const goal = [v[0] === null ? g[0] : v[0], v[1] === null ? g[1] : v[1], v[2] === null ? g[2] : v[2] * Math.PI / 180];
    api("POST", "/api/scenario", { goal }).catch(() => {});
  }
  ["goal-x", "goal-y", "goal-theta"].forEach((id) => $(id).addEventListener("change", goalFromFields));
  function sizesFromFields(which) {
    const a = which === "desk" ? [numberOf("desk-w"), numberOf("desk-d")] : [numberOf("sheet-l"), numberOf("sheet-w")];
    if (a[0] === null || a[1] === null) return;
    const edit = {}; edit[which === "desk" ? "desk_size" : "sheet_size"] = a;
    api("POST", "/api/scenario", edit).catch(() => {});
  }
  ["desk-w", "desk-d"].forEach((id) => $(id).addEventListener("change", () => sizesFromFields("desk")));
  ["sheet-l", "sheet-w"].forEach((id) => $(id).addEventListener("change", () => sizesFromFields("sheet")));

  // -- obstacles ----------------------------------------------------------------------------
  function obstacleList() { return S.status.scene.obstacles.map((P) => P.map((p) => p.slice())); }
  function setTool(tool) {
    S.tool = S.tool === tool ? null : tool;
    S.polyDraft = [];
    $("draw-rect").classList.toggle("active", S.tool === "rect");
    $("draw-poly").classList.toggle("active", S.tool === "poly");
    drawDraft();
  }
  $("draw-rect").addEventListener("click", () => setTool("rect"));
  $("draw-poly").addEventListener("click", () => setTool("poly"));
  function drawDraft() {
    const d = S.drag, r = $("draft");
    if (d && d.kind === "rect") {
      r.removeAttribute("hidden");
      r.setAttribute("x", Math.min(d.from[0], d.to[0])); r.setAttribute("y", Math.min(d.from[1], d.to[1]));
      r.setAttribute("width", Math.abs(d.to[0] - d.from[0])); r.setAttribute("height", Math.abs(d.to[1] - d.from[1]));
    } else r.setAttribute("hidden", "");
    const pl = $("draft-poly");
    if (S.polyDraft.length) { pl.removeAttribute("hidden"); pl.setAttribute("points", pts(S.polyDraft)); }
    else pl.setAttribute("hidden", "");
  }
  function commitRect(d) {
    const x0 = Math.min(d.from[0], d.to[0]), x1 = Math.max(d.from[0], d.to[0]);
    const y0 = Math.min(d.from[1], d.to[1]), y1 = Math.max(d.from[1], d.to[1]);
    if (x1 - x0 < 0.003 || y1 - y0 < 0.003) return;
    const list = obstacleList();
    list.push([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]);
    setTool(null);
    api("POST", "/api/scenario", { obstacles: list }).catch(() => {});
  }
  $("desk").addEventListener("dblclick", () => {
    if (S.tool !== "poly") return;
    const P = S.polyDraft.slice(0, -1); // the double click added its point twice
    setTool(null);
    if (P.length < 3) { showRefusal("a polygon needs at least 3 points"); return; }
    const list = obstacleList(); list.push(P);
    api("POST", "/api/scenario", { obstacles: list }).catch(() => {});
  });
  function startObstacleDrag(evt, i) {
    if (!editable() || S.tool) return;
    evt.stopPropagation(); evt.preventDefault();
    S.selected = i;
    $("delete-obstacle").disabled = false;
    S.drag = { kind: "obstacle", index: i, from: toDesk(evt), dx: 0, dy: 0, id: evt.pointerId };
    $("desk").setPointerCapture(evt.pointerId);
    drawScene();
  }
  function commitObstacleMove(d) {
    if (Math.hypot(d.dx, d.dy) < 1e-4) return;
    const list = obstacleList();
    list[d.index] = list[d.index].map((p) => [p[0] + d.dx, p[1] + d.dy]);
    api("POST", "/api/scenario", { obstacles: list }).catch(() => drawScene());
  }
  function deleteSelected() {
    if (S.selected < 0 || !editable()) return;
    const list = obstacleList(); list.splice(S.selected, 1);
    S.selected = -1;
    api("POST", "/api/scenario", { obstacles: list }).catch(() => {});
  }
  $("delete-obstacle").addEventListener("click", deleteSelected);

  // -- files --------------------------------------------------------------------------------
  $("upload").addEventListener("change", async () => {
    const f = $("upload").files[0]; if (!f) return;
    if (f.size > 1000000) { showRefusal("the file is over 1 MB: not a scenario"); return; }
    const text = await f.text();
    api("PUT", "/api/scenario?name=" + encodeURIComponent(f.name), text, true).catch(() => {});
    $("upload").value = "";
  });

  // -- commands -----------------------------------------------------------------------------
  $("plan-button").addEventListener("click", () => api("POST", "/api/plan", {}).catch(() => {}));
  $("go-button").addEventListener("click", () => api("POST", "/api/go", {}).catch(() => {}));
  // Stop goes over the live socket when it is open (the fastest way in), else over HTTP.
  function stop() {
    if (S.ws && S.ws.readyState === 1) S.ws.send(JSON.stringify({ type: "stop" }));
    else api("POST", "/api/stop", {}).catch(() => {});
  }
  $("stop-button").addEventListener("click", stop);
  $("take-control").addEventListener("click", () => {
    const who = S.status && S.status.controlled_by;
    if (who && !confirm(who + " has control. Take it over?")) return;
    api("POST", "/api/control", { action: "take" }).catch(() => {});
  });
  document.addEventListener("keydown", (e) => {
    const t = e.target, typing = t && (t.tagName === "TEXTAREA" || (t.tagName === "INPUT" && t.type === "text"));
    if (e.key === "Escape" || (e.key === " " && !typing)) {
      e.preventDefault(); stop();
      if (S.tool) setTool(null);
    } else if ((e.key === "Delete" || e.key === "Backspace") && S.selected >= 0 && !(t && t.tagName === "INPUT")) {
      deleteSelected();
    }
  });

  // -- the plan scrubber --------------------------------------------------------------------
  $("scrub").addEventListener("input", () => { S.scrubT = parseFloat($("scrub").value); S.playing = false; drawScrub(); });
  $("play").addEventListener("click", () => {
    if (!S.plan) return;
    S.playing = !S.playing;
    if (!S.playing) return;
    if (S.scrubT === null || S.scrubT >= S.plan.duration_s) S.scrubT = 0;
    let last = null;
    const step = (t) => {
      if (!S.playing || !S.plan) return;
      if (last !== null) S.scrubT = Math.min(S.scrubT + (t - last) / 1000, S.plan.duration_s);
      last = t;
      $("scrub").value = S.scrubT; drawScrub();
      if (S.scrubT >= S.plan.duration_s) { S.playing = false; return; }
      requestAnimationFrame(step);
    };
    requestAnimationFrame(step);
  });

  // -- start --------------------------------------------------------------------------------
  api("GET", "/api/status").then(connect).catch(() => setTimeout(connect, 1000));
})();
