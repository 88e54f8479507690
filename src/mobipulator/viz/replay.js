// mobipulator replay: draws a simulation result (inline JSON) on a canvas and plays it back.
// Poses between samples follow SE(2) geodesics, as in mobipulator/viz/scene.py: between two
// samples the simulated robot moves with one constant twist, so this reproduces the simulation.
(function () {
  "use strict";

  const data = JSON.parse(document.getElementById("replay-data").textContent);
  const S = data.samples;
  const N = S.t.length;
  const T_END = S.t[N - 1];
  const PI = Math.PI;
  const TWO_PI = 2 * Math.PI;
  const SMALL_ANGLE = 1e-6;
  // A closed-loop run (mobipulator run --html): the estimate, the camera, the plans, the replans.
  const RUN = data.run || null;

  // ---------------------------------------------------------------- SE(2) on [x, y, theta]
  function compose(a, b) {
    const c = Math.cos(a[2]), s = Math.sin(a[2]);
    return [a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]];
  }
  function inverse(a) {
    const c = Math.cos(a[2]), s = Math.sin(a[2]);
    return [-(c * a[0] + s * a[1]), -(-s * a[0] + c * a[1]), -a[2]];
  }
  function wrap(th) {
    const w = (((th + PI) % TWO_PI) + TWO_PI) % TWO_PI - PI;
    return w === -PI ? PI : w;
  }
  // (sin(t)/t, (1 - cos(t))/t) with their series near 0.
  function vcoef(t) {
    if (Math.abs(t) < SMALL_ANGLE) {
      const t2 = t * t;
      return [1 - t2 / 6 + (t2 * t2) / 120, t / 2 - (t * t2) / 24];
    }
    const h = Math.sin(t / 2);
    return [Math.sin(t) / t, (2 * h * h) / t];
  }
  function expSE2(xi) {
    const [a, b] = vcoef(xi[2]);
    return [a * xi[0] - b * xi[1], b * xi[0] + a * xi[1], xi[2]];
  }
  function logSE2(T) {
    const th = wrap(T[2]);
    const [a, b] = vcoef(th);
    const det = a * a + b * b;
    return [(a * T[0] + b * T[1]) / det, (-b * T[0] + a * T[1]) / det, th];
  }
  function apply(T, p) {
    const c = Math.cos(T[2]), s = Math.sin(T[2]);
    return [T[0] + c * p[0] - s * p[1], T[1] + s * p[0] + c * p[1]];
  }

  // Index i of the sample interval [t_i, t_i+1] holding t (numpy searchsorted side="right" - 1).
  function sampleIndex(t) {
    let lo = 0, hi = N;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (S.t[mid] <= t) lo = mid + 1; else hi = mid;
    }
    return Math.min(Math.max(lo - 1, 0), Math.max(N - 2, 0));
  }
  function fraction(i, t) {
    if (N < 2) return 0;
    const span = S.t[i + 1] - S.t[i];
    return span > 0 ? (t - S.t[i]) / span : 0;
  }
  function clampTime(t) {
    return Math.min(Math.max(Number(t), S.t[0]), T_END);
  }
  function interpPose(poses, t) {
    if (N < 2) return poses[0].slice();
    const i = sampleIndex(t);
    const a = poses[i], b = poses[i + 1];
    const xi = logSE2(compose(inverse(a), b));
    const s = fraction(i, t);
    return compose(a, expSE2([xi[0] * s, xi[1] * s, xi[2] * s]));
  }
  function interpClearances(t) {
    const C = S.clearances;
    if (!C.length || !C[0].length) return [];
    if (N < 2) return C[0].slice();
    const i = sampleIndex(t), s = fraction(i, t);
    return C[i].map((a, k) => {
      const b = C[i + 1][k];
      return a === null || b === null ? null : a + s * (b - a);
    });
  }
  const segStarts = data.segments.map((g) => g.start);
  function segmentAt(t) {
    let lo = 0, hi = segStarts.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (segStarts[mid] <= t) lo = mid + 1; else hi = mid;
    }
    return Math.min(Math.max(lo - 1, 0), Math.max(segStarts.length - 1, 0));
  }
  function stateAt(t) {
    t = clampTime(t);
    const robot = interpPose(S.robot, t);
    const shape = interpPose(S.shape, t);
    const sheet = compose(robot, inverse(shape));
    return { time: t, robot: robot, shape: shape, sheet: sheet };
  }

  // The ideal model's ghost of a friction run: its pose at t on its own samples.
  function interpOn(times, poses, t) {
    const n = times.length;
    if (n < 2) return poses[0].slice();
    if (t >= times[n - 1]) return poses[n - 1].slice();
    let lo = 0, hi = n;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (times[mid] <= t) lo = mid + 1; else hi = mid;
    }
    const i = Math.min(Math.max(lo - 1, 0), n - 2);
    const span = times[i + 1] - times[i];
    const s = span > 0 ? Math.min(Math.max((t - times[i]) / span, 0), 1) : 0;
    const xi = logSE2(compose(inverse(poses[i]), poses[i + 1]));
    return compose(poses[i], expSE2([xi[0] * s, xi[1] * s, xi[2] * s]));
  }
  // Slip colour: dark blue (no slip) to yellow (data.slip.max and faster), as matplotlib's plasma.
  function slipColour(v) {
    const x = Math.min(Math.max(v / data.slip.max, 0), 1);
    const stops = [[13, 8, 135], [126, 3, 168], [204, 71, 120], [248, 149, 64], [240, 249, 33]];
    const f = x * (stops.length - 1), k = Math.min(Math.floor(f), stops.length - 2), u = f - k;
    const c = stops[k].map((a, j) => Math.round(a + u * (stops[k + 1][j] - a)));
    return `rgb(${c[0]},${c[1]},${c[2]})`;
  }
  function slipAt(t) {
    if (!data.slip) return null;
    return data.slip.speed[Math.min(sampleIndex(t) + (N > 1 && t > S.t[sampleIndex(t)] ? 1 : 0), N - 1)];
  }

  // The last sample at or before t (the command of the step that starts there).
  function sampleAtOrBefore(t) {
    let lo = 0, hi = N;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (S.t[mid] <= t) lo = mid + 1; else hi = mid;
    }
    return Math.max(lo - 1, 0);
  }
  // Position covariance (xx, xy, yy) at t, linear between samples.
  function interpCov(rows, t) {
    if (N < 2) return rows[0].slice();
    const i = sampleIndex(t), s = fraction(i, t);
    return rows[i].map((a, k) => a + s * (rows[i + 1][k] - a));
  }
  // The ellipse of a 2-D Gaussian: semi-axes at `sigmas` standard deviations and the angle of
  // the first axis [rad].
  function ellipseOf(cov, sigmas) {
    const [xx, xy, yy] = cov;
    const m = (xx + yy) / 2, d = Math.sqrt(((xx - yy) / 2) ** 2 + xy * xy);
    const l1 = Math.max(m + d, 0), l2 = Math.max(m - d, 0);
    return { axes: [sigmas * Math.sqrt(l1), sigmas * Math.sqrt(l2)], angle: 0.5 * Math.atan2(2 * xy, xx - yy) };
  }
  function ellipsePoints(c, e, scale) {
    const ca = Math.cos(e.angle), sa = Math.sin(e.angle), pts = [];
    for (let k = 0; k < 48; k++) {
      const u = (TWO_PI * k) / 48;
      const a = scale * e.axes[0] * Math.cos(u), b = scale * e.axes[1] * Math.sin(u);
      pts.push([c[0] + ca * a - sa * b, c[1] + sa * a + ca * b]);
    }
    return pts;
  }
  const LAYERS = RUN ? [
    ["true", "true robot and sheet", COLOURS_OR("robot")],
    ["estimate", "estimated robot and sheet", COLOURS_OR("estimate")],
    ["ellipses", "uncertainty ellipses", COLOURS_OR("estimate")],
    ["camera", "camera measurements", COLOURS_OR("event")],
    ["plan", "planned path", COLOURS_OR("plan")],
    ["replans", "replans", COLOURS_OR("replan")],
  ] : [];
  function COLOURS_OR(name) { return data.colours[name] || "#888"; }
  const layerOn = {};
  LAYERS.forEach((l) => { layerOn[l[0]] = true; });
  function shown(name) { return !RUN || layerOn[name]; }
  let ellipseScale = RUN ? RUN.ellipse_scale : 1;
  function activePlan(t) {
    let k = null;
    RUN.plans.forEach((p, j) => { if (p.time <= t + 1e-12) k = j; });
    return k;
  }

  // ---------------------------------------------------------------- geometry of what is drawn
  const R = data.robot;
  function rect(T, lx, ly) {
    const hx = lx / 2, hy = ly / 2;
    return [[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]].map((p) => apply(T, p));
  }
  function robotOutline(T) {
    return {
      footprint: R.footprint.map((p) => apply(T, p)),
      wheels: R.wheels.map((w) => rect(compose(T, [w[0], w[1], 0]), 2 * R.wheel_radius, R.wheel_width)),
      nose: [apply(T, [0, 0]), apply(T, [R.half_length + R.wheel_radius, 0])],
    };
  }
  const SHEET = data.sheet_size;
  function sheetMark(T) {
    const hx = SHEET[0] / 2, hy = SHEET[1] / 2, d = SHEET[0] / 12;
    return [[hx, hy], [hx - d, hy], [hx - d, -hy], [hx, -hy]].map((p) => apply(T, p));
  }

  // ---------------------------------------------------------------- view: world <-> canvas
  const canvas = document.getElementById("view");
  const ctx = canvas.getContext("2d");
  const view = { scale: 1, cx: 0, cy: 0 };
  let fitMode = 0;
  function cssSize() {
    const r = canvas.getBoundingClientRect();
    return [Math.max(r.width, 1), Math.max(r.height, 1)];
  }
  function toScreen(p) {
    const [w, h] = cssSize();
    return [w / 2 + (p[0] - view.cx) * view.scale, h / 2 - (p[1] - view.cy) * view.scale];
  }
  function toWorld(q) {
    const [w, h] = cssSize();
    return [view.cx + (q[0] - w / 2) / view.scale, view.cy - (q[1] - h / 2) / view.scale];
  }
  function fit(box) {
    const [w, h] = cssSize();
    const bw = Math.max(box[1] - box[0], 1e-3), bh = Math.max(box[3] - box[2], 1e-3);
    view.scale = 0.94 * Math.min(w / bw, h / bh);
    view.cx = (box[0] + box[1]) / 2;
    view.cy = (box[2] + box[3]) / 2;
  }
  function fitNext() {
    const W = data.desk[0], D = data.desk[1];
    fit(fitMode === 0 ? data.view_box : [0, W, 0, D]);
    fitMode = 1 - fitMode;
    draw();
  }

  // ---------------------------------------------------------------- drawing
  const COL = data.colours;
  function path(pts, close) {
    ctx.beginPath();
    pts.forEach((p, k) => {
      const q = toScreen(p);
      if (k === 0) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]);
    });
    if (close) ctx.closePath();
  }
  function poly(pts, fill, stroke, width, dash) {
    path(pts, true);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) {
      ctx.setLineDash(dash || []);
      ctx.strokeStyle = stroke; ctx.lineWidth = width || 1; ctx.stroke();
      ctx.setLineDash([]);
    }
  }
  function line(pts, stroke, width, dash) {
    if (pts.length < 2) return;
    path(pts, false);
    ctx.setLineDash(dash || []);
    ctx.strokeStyle = stroke; ctx.lineWidth = width; ctx.stroke();
    ctx.setLineDash([]);
  }
  function cross(p, size, colour) {
    const q = toScreen(p);
    ctx.strokeStyle = colour; ctx.lineWidth = 3;
    ctx.beginPath();
    ctx.moveTo(q[0] - size, q[1] - size); ctx.lineTo(q[0] + size, q[1] + size);
    ctx.moveTo(q[0] - size, q[1] + size); ctx.lineTo(q[0] + size, q[1] - size);
    ctx.stroke();
  }
  function drawRobot(o, alpha, ghost) {
    ctx.globalAlpha = alpha;
    if (ghost) {
      poly(o.footprint, null, "#666", 1, [2, 3]);
    } else {
      poly(o.footprint, "rgba(255,255,255,0.6)", COL.robot, 1.2);
      o.wheels.forEach((w, k) => poly(w, k < 2 ? COL.hand : COL.foot, "#000", 0.6));
      line(o.nose, COL.robot, 1.6);
    }
    ctx.globalAlpha = 1;
  }
  function scaleBar() {
    const [, h] = cssSize();
    const target = 110 / view.scale;
    const steps = [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5];
    let len = steps[0];
    for (const s of steps) if (s <= target) len = s;
    const px = len * view.scale, x0 = 12, y0 = h - 14;
    ctx.strokeStyle = "#222"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x0 + px, y0);
    ctx.moveTo(x0, y0 - 4); ctx.lineTo(x0, y0 + 4);
    ctx.moveTo(x0 + px, y0 - 4); ctx.lineTo(x0 + px, y0 + 4); ctx.stroke();
    ctx.fillStyle = "#222"; ctx.font = "11px sans-serif";
    const label = len >= 1 ? len + " m" : len >= 0.01 ? Math.round(len * 100) + " cm" : Math.round(len * 1000) + " mm";
    ctx.fillText(label, x0 + px + 6, y0 + 4);
  }

  let current = stateAt(0);
  let drawn = null;
  function draw() {
    const dpr = window.devicePixelRatio || 1;
    const [w, h] = cssSize();
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#e4e4e4";
    ctx.fillRect(0, 0, w, h);
    const W = data.desk[0], D = data.desk[1];
    poly([[0, 0], [W, 0], [W, D], [0, D]], COL.desk, "#4d4d4d", 1.5);
    data.obstacles.forEach((ob) => poly(ob, COL.obstacle, "#333", 1));
    // ghosts: start and goal
    poly(rect(data.goal.sheet, SHEET[0], SHEET[1]), "rgba(44,160,44,0.15)", COL.goal, 1.2);
    poly(rect(data.start.sheet, SHEET[0], SHEET[1]), null, "#777", 1, [6, 4]);
    drawRobot(robotOutline(data.start.robot), 1, true);
    if (data.goal.robot) drawRobot(robotOutline(data.goal.robot), 1, true);
    const st = current;
    const runDrawn = RUN ? drawRunUnder(st) : null;
    const showTrue = shown("true");
    // full traces, faint; the travelled part, bold
    const upto = S.t.findIndex((x) => x > st.time);
    const k = upto < 0 ? N : upto;
    const sheetCorners = rect(st.sheet, SHEET[0], SHEET[1]);
    if (showTrue) {
      ctx.globalAlpha = 0.3;
      line(S.sheet, COL.sheet_edge, 1);
      line(S.robot, COL.robot, 1);
      ctx.globalAlpha = 1;
      line(S.sheet.slice(0, k).concat([st.sheet]), COL.sheet_edge, 1.6);
      line(S.robot.slice(0, k).concat([st.robot]), COL.robot, 1.2, [6, 3, 2, 3]);
      // the sheet, then the robot on it
      poly(sheetCorners, "rgba(240,230,140,0.6)", COL.sheet_edge, 1.3);
      poly(sheetMark(st.sheet), "rgba(128,128,0,0.45)", null);
    }
    let ghost = null;
    if (data.ideal) {
      ghost = { robot: interpOn(data.ideal.t, data.ideal.robot, st.time) };
      ghost.sheet = interpOn(data.ideal.t, data.ideal.sheet, st.time);
      line(data.ideal.sheet, COL.ideal, 1, [5, 4]);
      poly(rect(ghost.sheet, SHEET[0], SHEET[1]), null, COL.ideal, 1.3, [5, 4]);
      poly(robotOutline(ghost.robot).footprint, null, COL.ideal, 1.2, [2, 3]);
    }
    let slipNow = null;
    if (data.slip) {
      data.slip.marks.forEach((m, j) => {
        if (data.slip.times[j] > st.time) return;
        const q = toScreen([m[0], m[1]]);
        ctx.fillStyle = slipColour(m[2]);
        ctx.beginPath(); ctx.arc(q[0], q[1], 2.5, 0, TWO_PI); ctx.fill();
      });
      slipNow = slipAt(st.time);
    }
    const outline = robotOutline(st.robot);
    if (showTrue) drawRobot(outline, 1, false);
    if (RUN) drawRunOver(st, runDrawn);
    if (slipNow) {
      // each wheel ringed in its slip colour at this instant
      outline.wheels.forEach((w, k) => poly(w, null, slipColour(slipNow[k]), 2.5));
    }
    data.events.forEach((e) => {
      ctx.globalAlpha = st.time >= e.time - 1e-12 ? 1 : 0.25;
      cross(e.point_desk, 7, COL.event);
      ctx.globalAlpha = 1;
    });
    scaleBar();
    drawn = {
      time: st.time,
      robot: st.robot.slice(),
      shape: st.shape.slice(),
      sheet: st.sheet.slice(),
      robot_footprint: outline.footprint,
      wheels: outline.wheels,
      sheet_corners: sheetCorners,
      // event crosses at their witness points [m], in the order of data.events
      event_markers: data.events.map((e) => e.point_desk.slice()),
      // a friction run: the ideal ghost's poses and the wheels' slip speeds [m/s] now
      ideal: ghost,
      wheel_slip: slipNow ? slipNow.slice(0, 4) : null,
      // a closed-loop run: what its layers drew (see drawRunOver)
      run: runDrawn,
    };
  }

  // The run's layers under the true robot and sheet: the plans, the camera's dots.
  function drawRunUnder(st) {
    const t = st.time;
    const out = {
      layers: Object.assign({}, layerOn),
      true_drawn: layerOn["true"],
      plan: null,
      plan_drawn: false,
      measurements: { fused: 0, gated: 0, reacquired: 0, late: 0 },
      estimate: null,
      ellipses: null,
      replan_markers: [],
      ellipse_scale: ellipseScale,
    };
    const ap = activePlan(t);
    out.plan = ap;
    if (layerOn.plan && ap !== null) {
      RUN.plans.forEach((p, j) => {
        if (j === ap) return;
        ctx.globalAlpha = j < ap ? 0.25 : 0.12;
        line(p.sheet, COL.plan, 1, [3, 3]);
        ctx.globalAlpha = 1;
      });
      const p = RUN.plans[ap];
      line(p.robot, COL.plan, 1.2, [6, 3]);
      line(p.sheet, COL.plan, 2);
      poly(rect(p.sheet[p.sheet.length - 1], SHEET[0], SHEET[1]), null, COL.plan, 1, [4, 4]);
      out.plan_drawn = true;
    }
    if (layerOn.camera) {
      const M = RUN.measurements;
      for (let j = 0; j < M.t.length; j++) {
        if (M.t[j] > t + 1e-12) break;
        const recent = t - M.t[j] <= 1.0;
        [["robot", M.fate_robot[j]], ["sheet", M.fate_sheet[j]]].forEach(([part, fate]) => {
          const pose = M[part][j];
          if (!pose || fate === "unseen") return;
          out.measurements[fate] += 1;
          const q = toScreen(pose);
          const c = COL.fates[fate];
          ctx.globalAlpha = recent ? 1 : 0.35;
          ctx.strokeStyle = c; ctx.fillStyle = c; ctx.lineWidth = 1.5;
          ctx.beginPath();
          if (fate === "fused") {
            ctx.arc(q[0], q[1], 1.8, 0, TWO_PI); ctx.fill();
          } else if (fate === "gated") {
            ctx.moveTo(q[0] - 4, q[1] - 4); ctx.lineTo(q[0] + 4, q[1] + 4);
            ctx.moveTo(q[0] - 4, q[1] + 4); ctx.lineTo(q[0] + 4, q[1] - 4); ctx.stroke();
          } else {
            ctx.arc(q[0], q[1], 4, 0, TWO_PI); ctx.stroke();
          }
          ctx.globalAlpha = 1;
        });
      }
    }
    return out;
  }

  // The run's layers over the true robot: the estimate, its ellipses, the replan markers.
  function drawRunOver(st, out) {
    const t = st.time;
    const E = RUN.estimate;
    const robot = interpPose(E.robot, t), sheet = interpPose(E.sheet, t);
    const covR = interpCov(E.cov_robot, t), covS = interpCov(E.cov_sheet, t);
    if (layerOn.estimate) {
      poly(rect(sheet, SHEET[0], SHEET[1]), null, COL.estimate, 1.6, [7, 4]);
      const o = robotOutline(robot);
      poly(o.footprint, null, COL.estimate, 1.4, [4, 3]);
      line(o.nose, COL.estimate, 1.4);
      out.estimate = {
        robot: robot, sheet: sheet, cov_robot: covR, cov_sheet: covS,
        sheet_corners: rect(sheet, SHEET[0], SHEET[1]), robot_footprint: o.footprint,
      };
    }
    if (layerOn.ellipses) {
      const er = ellipseOf(covR, RUN.sigmas), es = ellipseOf(covS, RUN.sigmas);
      [[robot, er], [sheet, es]].forEach(([c, e]) => {
        poly(ellipsePoints(c, e, ellipseScale), "rgba(148,103,189,0.18)", COL.estimate, 1.2);
      });
      out.ellipses = {
        robot: { centre: [robot[0], robot[1]], axes: er.axes, angle: er.angle },
        sheet: { centre: [sheet[0], sheet[1]], axes: es.axes, angle: es.angle },
        scale: ellipseScale,
      };
    }
    if (layerOn.replans) {
      RUN.replan_list.forEach((r, j) => {
        const q = toScreen(r.sheet);
        ctx.globalAlpha = r.time <= t + 1e-12 ? 1 : 0.3;
        ctx.fillStyle = COL.replan; ctx.strokeStyle = "#fff"; ctx.lineWidth = 1;
        ctx.beginPath();
        ctx.moveTo(q[0], q[1] - 8); ctx.lineTo(q[0] + 7, q[1]); ctx.lineTo(q[0], q[1] + 8); ctx.lineTo(q[0] - 7, q[1]);
        ctx.closePath(); ctx.fill(); ctx.stroke();
        ctx.fillStyle = "#fff"; ctx.font = "bold 9px sans-serif"; ctx.textAlign = "center";
        ctx.fillText(String(j + 1), q[0], q[1] + 3);
        ctx.textAlign = "start";
        ctx.globalAlpha = 1;
        out.replan_markers.push([r.sheet[0], r.sheet[1]]);
      });
    }
  }

  // ---------------------------------------------------------------- panel and controls
  const $ = (id) => document.getElementById(id);
  const slider = $("slider"), playBtn = $("play"), speedSel = $("speed");
  slider.max = String(T_END);
  const fmt = (v, d) => (v + 0).toFixed(d);
  const deg = (r) => (wrap(r) * 180) / PI;
  function poseCells(T) {
    return `<td class="num">${fmt(T[0] * 1000, 1)} mm</td><td class="num">${fmt(T[1] * 1000, 1)} mm</td>` +
      `<td class="num">${fmt(deg(T[2]), 2)}&deg;</td>`;
  }
  function escapeHtml(s) {
    return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
  }
  let currentSeg = -1;
  let clearNow = [];
  function updatePanel() {
    const st = current;
    $("time-line").textContent = `t = ${fmt(st.time, 3)} s of ${fmt(T_END, 3)} s (plan ${fmt(data.plan_duration, 3)} s)`;
    $("clock").textContent = `${fmt(st.time, 2)} / ${fmt(T_END, 2)} s`;
    if (data.segments.length) {
      const k = segmentAt(st.time);
      const g = data.segments[k];
      $("segment-index").textContent = `${k + 1}/${data.segments.length}:`;
      $("segment-label").textContent = g.label || "(no label)";
      const names = ["w1 front-left hand", "w2 front-right hand", "w3 rear-left foot", "w4 rear-right foot"];
      const speeds = RUN ? RUN.commands[sampleAtOrBefore(st.time)] : g.wheel_speeds;
      $("wheels").innerHTML = speeds.map((v, j) =>
        `<tr><td><span class="swatch" style="background:${j < 2 ? COL.hand : COL.foot}"></span>${names[j]}</td>` +
        `<td class="num">${fmt(v, 3)} rad/s</td></tr>`).join("");
      if (k !== currentSeg) {
        document.querySelectorAll(".band").forEach((b) => {
          const on = Number(b.dataset.first) <= k && k <= Number(b.dataset.last);
          b.classList.toggle("current", on);
        });
        currentSeg = k;
      }
    } else {
      $("segment-index").textContent = "";
      $("segment-label").textContent = "no segments";
      $("wheels").innerHTML = "";
    }
    const tag = RUN ? " (true)" : "";
    $("poses").innerHTML =
      `<tr><td>robot on desk${tag}</td>${poseCells(st.robot)}</tr>` +
      `<tr><td>sheet on desk${tag}</td>${poseCells(st.sheet)}</tr>` +
      `<tr><td>robot on sheet${tag}</td>${poseCells(st.shape)}</tr>`;
    if (RUN) updateRunPanel(st);
    clearNow = interpClearances(st.time);
    if (!clearNow.length) {
      $("clearances").innerHTML = `<tr class="inf"><td>constraints were not checked</td></tr>`;
    } else {
      $("clearances").innerHTML = clearNow.map((v, j) => {
        const c = data.constraints[j];
        if (v === null) return `<tr class="inf" title="${escapeHtml(c.description)}"><td>${c.name}</td><td class="num">no obstacles</td></tr>`;
        return `<tr class="${v < 0 ? "bad" : ""}" title="${escapeHtml(c.description)}"><td>${c.name}</td>` +
          `<td class="num">${fmt(v * 1000, 1)} mm</td></tr>`;
      }).join("");
    }
  }
  function updateRunPanel(st) {
    const t = st.time, E = RUN.estimate;
    const er = interpPose(E.robot, t), es = interpPose(E.sheet, t);
    const cr = interpCov(E.cov_robot, t), cs = interpCov(E.cov_sheet, t);
    const std = (c) => Math.sqrt(Math.max((c[0] + c[2]) / 2 + Math.sqrt(((c[0] - c[2]) / 2) ** 2 + c[1] * c[1]), 0));
    const off = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);
    $("estimate").innerHTML =
      `<tr><td>robot</td>${poseCells(er)}</tr>` +
      `<tr><td>sheet</td>${poseCells(es)}</tr>` +
      `<tr><td>robot off by</td><td class="num">${fmt(off(er, st.robot) * 1000, 2)} mm</td><td>std</td><td class="num">${fmt(std(cr) * 1000, 2)} mm</td></tr>` +
      `<tr><td>sheet off by</td><td class="num">${fmt(off(es, st.sheet) * 1000, 2)} mm</td><td>std</td><td class="num">${fmt(std(cs) * 1000, 2)} mm</td></tr>`;
    const M = RUN.measurements, n = { fused: 0, gated: 0, reacquired: 0, late: 0 };
    let last = null;
    for (let j = 0; j < M.t.length && M.t[j] <= t + 1e-12; j++) {
      last = M.t[j];
      [M.fate_robot[j], M.fate_sheet[j]].forEach((f) => { if (f !== "unseen") n[f] += 1; });
    }
    const lost = RUN.lost_frames.filter((x) => x <= t + 1e-12).length;
    $("camera").textContent = `poses so far: ${n.fused} fused, ${n.gated} refused by the gate, ` +
      `${n.reacquired} reacquired, ${n.late} dropped as late; ${lost} frame(s) lost` +
      (last === null ? "" : `; last frame taken at ${fmt(last, 2)} s`);
    document.querySelectorAll("#events li.run-event").forEach((li) => {
      li.classList.toggle("past", Number(li.dataset.time) <= t + 1e-12);
    });
  }
  function setTime(t) {
    current = stateAt(t);
    slider.value = String(current.time);
    draw();
    updatePanel();
    return current.time;
  }

  let playing = false, lastFrame = 0, speed = 1;
  function tick(now) {
    if (!playing) return;
    const dt = (now - lastFrame) / 1000;
    lastFrame = now;
    const t = current.time + dt * speed;
    setTime(t);
    if (t >= T_END) { pause(); return; }
    window.requestAnimationFrame(tick);
  }
  function play() {
    if (playing) return;
    if (current.time >= T_END) setTime(0);
    playing = true;
    playBtn.textContent = "Pause";
    lastFrame = performance.now();
    window.requestAnimationFrame(tick);
  }
  function pause() {
    playing = false;
    playBtn.textContent = "Play";
  }
  function setSpeed(v) {
    v = Number(v);
    if (!(v > 0 && isFinite(v))) throw new RangeError("speed must be a finite number > 0, got " + v);
    speed = v;
    const opt = Array.from(speedSel.options).find((o) => Number(o.value) === v);
    if (opt) speedSel.value = opt.value;
    return speed;
  }

  playBtn.addEventListener("click", () => (playing ? pause() : play()));
  speedSel.addEventListener("change", () => setSpeed(speedSel.value));
  slider.addEventListener("input", () => { pause(); setTime(Number(slider.value)); });
  $("fit").addEventListener("click", fitNext);
  document.addEventListener("keydown", (ev) => {
    if (ev.target && (ev.target.tagName === "SELECT" || ev.target.type === "checkbox")) return;
    const step = ev.shiftKey ? 1 : 0.1;
    if (ev.key === " ") { ev.preventDefault(); playing ? pause() : play(); }
    else if (ev.key === "ArrowRight" && ev.target !== slider) { pause(); setTime(current.time + step); }
    else if (ev.key === "ArrowLeft" && ev.target !== slider) { pause(); setTime(current.time - step); }
    else if (ev.key === "Home") { pause(); setTime(0); }
    else if (ev.key === "End") { pause(); setTime(T_END); }
  });

  // markers above the slider (events) and segment bands below it
  const marks = $("marks");
  data.events.forEach((e) => {
    const m = document.createElement("div");
    m.className = "mark";
    m.style.left = `${(100 * e.time) / Math.max(T_END, 1e-12)}%`;
    m.title = `${e.constraint} at ${fmt(e.time, 3)} s`;
    m.addEventListener("click", () => { pause(); setTime(e.time); });
    marks.appendChild(m);
  });
  // Bands cover the simulated time only, like the slider (a run stopped at an event is shorter
  // than its plan).
  const bands = $("bands");
  const SPAN = Math.max(T_END, 1e-12);
  data.bands.forEach((b) => {
    const visible = Math.min(b.end, T_END) - b.start;
    if (!(visible > 0) && !(b.start === 0 && T_END === 0)) return;
    const d = document.createElement("div");
    d.className = "band";
    d.style.flex = `0 0 ${(100 * Math.max(visible, 0)) / SPAN}%`;
    d.title = `${b.label || "(no label)"}: ${fmt(b.start, 2)}-${fmt(b.end, 2)} s`;
    d.dataset.first = b.first;
    d.dataset.last = b.last;
    d.addEventListener("click", () => { pause(); setTime(b.start); });
    bands.appendChild(d);
  });
  if (RUN) {
    RUN.replan_list.forEach((r, j) => {
      const m = document.createElement("div");
      m.className = "mark replan-mark";
      m.style.left = `${(100 * r.time) / Math.max(T_END, 1e-12)}%`;
      m.title = `replan ${j + 1} at ${fmt(r.time, 2)} s: ${r.reason}`;
      m.addEventListener("click", () => { pause(); setTime(r.time); });
      marks.appendChild(m);
    });
    RUN.lost_frames.forEach((x) => {
      const m = document.createElement("div");
      m.className = "lost-mark";
      m.style.left = `${(100 * x) / Math.max(T_END, 1e-12)}%`;
      m.title = `frame taken at ${fmt(x, 2)} s lost`;
      marks.appendChild(m);
    });
    $("run-panel").hidden = false;
    $("run-layers").hidden = false;
    const box = $("layers");
    LAYERS.forEach(([name, label, colour]) => {
      const l = document.createElement("label");
      l.innerHTML = `<input type="checkbox" data-layer="${name}" checked> <span class="swatch" style="background:${colour}"></span>${label}`;
      l.querySelector("input").addEventListener("change", (ev) => {
        layerOn[name] = ev.target.checked;
        draw();
      });
      box.appendChild(l);
    });
    const es = $("ellipse-scale");
    es.value = String(ellipseScale);
    es.addEventListener("change", () => { ellipseScale = Number(es.value); draw(); });
    const rl = $("replans");
    if (!RUN.replan_list.length) rl.innerHTML = "<li style='color:#666;list-style:none;margin-left:-22px'>none</li>";
    RUN.replan_list.forEach((r) => {
      const li = document.createElement("li");
      li.textContent = `${fmt(r.time, 2)} s: ${r.reason}` +
        (r.planned ? (r.how === "rejoin" ? " (rejoined the plan)" : "") : " (no plan)");
      li.addEventListener("click", () => { pause(); setTime(r.time); });
      rl.appendChild(li);
    });
  }
  const evList = $("events");
  if (RUN) {
    RUN.events.forEach((e) => {
      const li = document.createElement("li");
      li.className = "run-event";
      li.dataset.time = String(e.time);
      li.textContent = `${fmt(e.time, 2)} s ${e.kind}: ${e.detail}`;
      li.addEventListener("click", () => { pause(); setTime(e.time); });
      evList.appendChild(li);
    });
  } else if (!data.events.length) evList.innerHTML = "<li style='color:#666;list-style:none;margin-left:-18px'>none</li>";
  if (!RUN) data.events.forEach((e) => {
    const li = document.createElement("li");
    li.textContent = `${fmt(e.time, 4)} s, segment ${e.segment + 1}: ${e.constraint} (${e.description})`;
    li.addEventListener("click", () => { pause(); setTime(e.time); });
    evList.appendChild(li);
  });

  // zoom (wheel, about the cursor) and pan (drag)
  canvas.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    const r = canvas.getBoundingClientRect();
    const q = [ev.clientX - r.left, ev.clientY - r.top];
    const before = toWorld(q);
    view.scale *= Math.exp(-ev.deltaY * 0.0015);
    view.scale = Math.min(Math.max(view.scale, 5), 1e6);
    const after = toWorld(q);
    view.cx += before[0] - after[0];
    view.cy += before[1] - after[1];
    draw();
  }, { passive: false });
  let drag = null;
  canvas.addEventListener("pointerdown", (ev) => {
    drag = { x: ev.clientX, y: ev.clientY, cx: view.cx, cy: view.cy };
    canvas.classList.add("dragging");
    canvas.setPointerCapture(ev.pointerId);
  });
  canvas.addEventListener("pointermove", (ev) => {
    const r = canvas.getBoundingClientRect();
    const p = toWorld([ev.clientX - r.left, ev.clientY - r.top]);
    $("cursor").textContent = `x ${fmt(p[0], 3)} m, y ${fmt(p[1], 3)} m`;
    if (!drag) return;
    view.cx = drag.cx - (ev.clientX - drag.x) / view.scale;
    view.cy = drag.cy + (ev.clientY - drag.y) / view.scale;
    draw();
  });
  const endDrag = () => { drag = null; canvas.classList.remove("dragging"); };
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  canvas.addEventListener("dblclick", fitNext);
  window.addEventListener("resize", () => draw());

  // header
  $("title").textContent = `${data.scenario.name}`;
  document.title = `mobipulator ${RUN ? "run " : ""}replay: ${data.scenario.name}`;
  const status = $("status");
  status.textContent = data.status;
  status.className = `status-${data.status}`;
  const ge = data.goal_error;
  $("summary").textContent = (RUN
    ? `${RUN.mode} loop, ${RUN.replans} replan(s), ${RUN.corrections} corrective move(s), ${fmt(T_END, 2)} s world time; `
    : `${data.segments.length} segments, ${fmt(T_END, 2)} s simulated; `) +
    `final sheet error ${fmt(ge.position_m * 1000, 1)} mm, ${fmt((ge.angle_rad * 180) / PI, 2)}\u00b0` +
    (data.scenario.description ? ` \u2014 ${data.scenario.description}` : "");

  fitNext();
  setTime(0);

  // A small API for tests and for people at the console.
  window.mobipulatorReplay = {
    data: data,
    duration: T_END,
    setTime: setTime,
    time: () => current.time,
    play: play,
    pause: pause,
    isPlaying: () => playing,
    setSpeed: setSpeed,
    speed: () => speed,
    // What was drawn last: poses [m, m, rad] and outlines [m] in desk coordinates.
    state: () => Object.assign({}, drawn, {
      segment: data.segments.length ? segmentAt(current.time) : null,
      label: data.segments.length ? data.segments[segmentAt(current.time)].label : null,
      wheel_speeds: RUN ? RUN.commands[sampleAtOrBefore(current.time)].slice()
        : data.segments.length ? data.segments[segmentAt(current.time)].wheel_speeds.slice() : null,
      clearances: Object.fromEntries(data.constraints.map((c, j) => [c.name, clearNow.length ? clearNow[j] : null])),
      playing: playing,
      speed: speed,
    }),
    view: () => ({ scale: view.scale, cx: view.cx, cy: view.cy }),
    // A run's layers: setLayer("estimate", false) hides one; setEllipseScale(x).
    setLayer: (name, on) => {
      if (!(name in layerOn)) throw new RangeError("no layer " + name);
      layerOn[name] = !!on;
      const box = document.querySelector(`#layers input[data-layer="${name}"]`);
      if (box) box.checked = !!on;
      draw();
      return layerOn[name];
    },
    setEllipseScale: (x) => {
      const v = Number(x);
      if (!(v > 0 && isFinite(v))) throw new RangeError("ellipse scale must be a finite number > 0, got " + x);
      ellipseScale = v;
      const sel = document.getElementById("ellipse-scale");
      if (sel && Array.from(sel.options).some((o) => Number(o.value) === v)) sel.value = String(v);
      draw();
      return ellipseScale;
    },
    toScreen: toScreen,
    toWorld: toWorld,
    ready: true,
  };
})();
