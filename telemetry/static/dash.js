// cableloop dashboard: one card per robot, fed by /events (Server-Sent Events, JSON batches).
// Everything from the network is data: it reaches the page as text (textContent) or numbers
// drawn on canvases, never as markup.
"use strict";
const robots = {};
let total = 0;
const KEEP = 60;        // s of every time series kept per robot (pause and zoom out into it)
const PATH_N = 600;     // points of the path panel (6 s at 100 Hz)
const MAX_ROBOTS = 32;  // cards kept: a new robot beyond removes the least recently heard of
const STATE = ["BOOT", "READY", "ENABLED", "FAULT"];
const FAULT = ["NONE", "OVER_FORCE", "STROKE_LIMIT", "COMMAND_TIMEOUT", "SENSOR_FAULT", "BUS_ERROR", "ESTOP", "E2E"];
const MODE = ["disabled", "force", "hold"];
const ROBOT = /^[A-Za-z0-9_.-]{1,64}$/;
const COLORS = ["#1565c0", "#ef6c00", "#2e7d32", "#ad1457", "#00838f", "#6d4c41"];
// One time window for every panel: `span` s wide, ending at the newest sample (live) or at `end` (paused).
const view = {span: 6, paused: false, end: null};

function el(tag, props, ...children) {
  const e = document.createElement(tag);
  Object.assign(e, props || {});
  for (const c of children) e.append(c);  // strings become text nodes
  return e;
}
const num = v => typeof v === "number" && Number.isFinite(v);
const fix = (v, d) => num(v) ? v.toFixed(d) : "–";
const f0 = v => fix(v, 0);
const str = v => typeof v === "string" ? v : JSON.stringify(v);

function card(name) {
  const root = document.getElementById("robots");
  if (!Object.keys(robots).length) root.replaceChildren();
  const panel = (title, kind) => el("div", {className: "panel"}, el("h3", {}, title),
                                    el("canvas", {id: `${kind}-${name}`, className: kind === "path" ? "" : "ts"}),
                                    el("div", {className: "legend", id: `legend-${kind}-${name}`}));
  const c = el("div", {className: "robot", id: "robot-" + name},
    el("h2", {}, name, " ", el("span", {className: "kv", id: "alive-" + name})),
    el("div", {className: "banner", id: "banner-" + name, hidden: true}),
    el("div", {className: "grid"},
      panel("end-effector path (x–y, m)", "path"),
      panel("cable tensions (N), Eq. 10 predicted", "cables"),
      panel("actuator forces fm (N)", "forces"),
      panel("position errors (µm, log)", "err"),
      el("div", {className: "panel"}, el("h3", {}, "loop timing"), el("div", {className: "kv", id: "timing-" + name}, "–"),
        el("h3", {}, "state"), el("div", {className: "kv", id: "state-" + name}, "–"),
        el("div", {}, "samples ", el("span", {id: "samples-" + name}, "0"), ", t = ", el("span", {id: "t-" + name}, "–"), " s"),
        el("h3", {}, "run summary"), el("div", {className: "kv", id: "summary-" + name}, "(while the run lasts)")),
      el("div", {className: "panel"}, el("h3", {}, "nodes"), el("div", {id: "nodes-" + name}, "–"),
        el("h3", {}, "events"), el("div", {className: "events", id: "events-" + name}))));
  root.appendChild(c);
  for (const cv of c.querySelectorAll("canvas.ts")) zoomable(cv);
  return {name, samples: 0, t: 0, path: [], cables: {}, forces: {}, err: [], track: [], margin: 0,
          pulleys: null, lastTruth: null, nodes: {}, nodeAlive: null, dirty: true, heard: 0,
          stop: null, summary: null};
}

function robot(name) {
  if (!ROBOT.test(name)) return null;
  if (!robots[name]) {
    const names = Object.keys(robots);
    if (names.length >= MAX_ROBOTS) {  // forget the least recently heard of
      const old = names.reduce((a, b) => robots[a].heard <= robots[b].heard ? a : b);
      document.getElementById("robot-" + old).remove();
      delete robots[old];
    }
    robots[name] = card(name);
  }
  robots[name].heard = performance.now();
  return robots[name];
}
function keep(a, row) {  // time-ordered, at most KEEP s
  a.push(row);
  while (a.length > 1 && a[a.length - 1][0] - a[0][0] > KEEP) a.shift();
  if (a.length > 20000) a.shift();
}
const point = v => Array.isArray(v) && v.length >= 2 && v.every(num) ? v : null;

function handle(item) {
  const k = item.key, m = item.msg;
  if (typeof k !== "string" || !m || typeof m !== "object") return;
  if (k === "alive") { if (Array.isArray(m)) showAlive(m); return; }
  const parts = k.split("/");
  const r = robot(parts[1]); const kind = parts.slice(2).join("/");
  if (!r) return;
  r.samples++; total++; r.dirty = true;
  if (!num(m.t)) { if (kind === "events") addEvent(r, m); return; }
  if (kind !== "events" && kind !== "config" && m.t < r.t - 1) newRun(r);  // the robot's clock restarted
  r.t = Math.max(r.t, m.t);
  if (kind === "state") {
    const plan = point(m.p_plan), est = point(m.p_est);
    r.path.push([m.t, plan, est, r.lastTruth]); if (r.path.length > PATH_N) r.path.shift();
    if (r.lastTruth && est) keep(r.err, [m.t, 1e6 * dist(est, r.lastTruth)]);
    if (est && plan) keep(r.track, [m.t, 1e6 * dist(est, plan)]);
    r.state = m;
  } else if (kind === "cables") {
    for (const [side, arr] of [["a", m.fa], ["b", m.fb]]) if (Array.isArray(arr)) arr.slice(0, 6).forEach((v, i) => {
      if (num(v)) keep(r.cables[side + (i + 1)] = r.cables[side + (i + 1)] || [], [m.t, v]); });
    if (num(m.margin)) r.margin = m.margin;
  } else if (kind.startsWith("actuators/")) {
    if (!Number.isInteger(m.node) || m.node < 1 || m.node > 6) return;
    r.nodes[m.node] = m;
    if (num(m.fm)) keep(r.forces[m.node] = r.forces[m.node] || [], [m.t, m.fm]);
  } else if (kind === "sim/truth") { const p = point(m.p); if (p) r.lastTruth = p; r.truthMsg = m; }
  else if (kind === "timing") { r.timing = m; }
  else if (kind === "events") { addEvent(r, m); }
  else if (kind === "config") { const c = m.config || {}, mech = c.mechanism || {};
    if (num((c.control || {}).tension_margin)) r.margin = c.control.tension_margin;
    if (num(mech.size)) r.size = mech.size; r.pulleys = pulleys(mech); }
}

function newRun(r) {
  Object.assign(r, {t: 0, path: [], cables: {}, forces: {}, err: [], track: [], nodes: {}, stop: null, summary: null,
                    lastTruth: null, truthMsg: null, state: null, timing: null});
  document.getElementById("banner-" + r.name).hidden = true;
  document.getElementById("summary-" + r.name).textContent = "(while the run lasts)";
  alarm();
}

function dist(a, b) { let s = 0; for (let i = 0; i < a.length; i++) s += (a[i] - b[i]) ** 2; return Math.sqrt(s); }

function pulleys(m) {
  if (Array.isArray(m.pulleys_a) && Array.isArray(m.pulleys_b)) return m.pulleys_a.concat(m.pulleys_b).map(point).filter(p => p);
  const s = m.size;
  if (!num(s)) return null;
  if (m.kind === "planar") return [[s, s], [-s, s], [-s, -s], [s, -s]];
  return [[s, 0, 0], [-s, 0, 0], [0, s, 0], [0, -s, 0], [0, 0, s], [0, 0, -s]];
}

// ------------------------------------------------------------------ events, stops, summary
function describe(info) {
  if (!info || typeof info !== "object") return info === undefined ? "" : str(info);
  const head = [info.reason, info.detail].filter(x => x !== undefined).map(str).join(": ");
  const rest = Object.entries(info).filter(([key]) => key !== "reason" && key !== "detail")
    .map(([key, v]) => `${key}=${str(v)}`).join(" ");
  return [head, rest].filter(x => x).join("  ");
}

function addEvent(r, m) {
  const box = document.getElementById("events-" + r.name);
  const kind = str(m.kind);
  if (kind === "summary") { showSummary(r, m); }
  else if (kind === "estop" || kind === "controlled_stop") {
    if (!(r.stop && r.stop.kind === "estop")) r.stop = {kind, t: m.t, info: m.info || {}};
    showBanner(r);
  }
  const text = kind === "summary" ? "run ended" : describe(m.info);
  box.prepend(el("div", {className: kind === "estop" ? "estop" : kind === "controlled_stop" ? "cstop" : ""},
                 `${fix(m.t, 3)} ${kind} ${text}`));
  while (box.childElementCount > 200) box.lastElementChild.remove();
}

function showBanner(r) {
  const b = document.getElementById("banner-" + r.name);
  const s = r.stop, sm = r.summary;
  if (s) {
    const what = s.kind === "estop" ? "E-STOP" : "CONTROLLED STOP";
    b.className = "banner " + (s.kind === "estop" ? "estop" : "cstop");
    b.replaceChildren(el("b", {}, `${what}: ${str(s.info.reason ?? "?")}`), ` at t = ${fix(s.t, 3)} s`,
                      sm ? " (run ended)" : "", el("div", {className: "detail"}, str(s.info.detail ?? "")));
  } else if (sm) {
    b.className = "banner " + (sm.completed ? "done" : "ended");
    b.replaceChildren(el("b", {}, sm.completed ? "RUN COMPLETED" : sm.interrupted ? "RUN STOPPED (interrupted)" : "RUN ENDED"),
                      ` at t = ${fix(sm.t, 3)} s`);
  }
  b.hidden = !(s || sm);
  alarm();
}

function alarm() {  // the header's banner: every robot in an e-stop, unmissable whichever card is in view
  const down = Object.values(robots).filter(r => r.stop && r.stop.kind === "estop").map(r => r.name);
  const a = document.getElementById("alarm");
  a.hidden = !down.length;
  a.textContent = down.length ? `E-STOP: ${down.join(", ")}` : "";
}

function showSummary(r, m) {
  const s = m.info && typeof m.info === "object" ? m.info : {};
  r.summary = {...s, t: m.t};
  if (s.estop && typeof s.estop === "object" && !(r.stop && r.stop.kind === "estop"))
    r.stop = {kind: "estop", t: m.t, info: s.estop};
  const both = v => v && typeof v === "object" ? `estimate ${fix(1e6 * v.estimate, 1)}, truth ${fix(1e6 * v.truth, 1)}` : fix(1e6 * v, 1);
  const rel = v => v && typeof v === "object" ? `${fix(100 * v.estimate, 3)} % / ${fix(100 * v.truth, 3)} %` : "–";
  document.getElementById("summary-" + r.name).textContent =
    `completed ${s.completed ? "yes" : "no"}${s.interrupted ? " (interrupted)" : ""}` +
    (s.estop ? `\ne-stop ${str(s.estop.reason)}` : "") +
    `\ntracking rms µm: ${both(s.tracking_rms)}\n  of amplitude: ${rel(s.tracking_rms_rel)}` +
    `\nmin tension ${fix(s.min_tension, 2)} N (predicted ${fix(s.min_predicted_tension, 2)} N), slack events ${f0(s.slack_events)}` +
    `\ndeadline misses ${f0(s.deadline_misses)}, cycles ${f0(s.cycles)}` +
    (num(s.simulated_s) ? `\nsimulated ${fix(s.simulated_s, 2)} s, ${fix(s.real_time_factor, 1)}× real time` : "");
  showBanner(r);
}

function showAlive(keys) {
  keys = keys.filter(k => typeof k === "string");
  for (const name of Object.keys(robots)) {
    const mine = keys.filter(k => k.split("/")[1] === name).map(k => k.split("/").slice(2).join("/"));
    document.getElementById("alive-" + name).textContent = mine.length ? "up: " + mine.join(", ") : "(no liveliness)";
    robots[name].nodeAlive = new Set(mine.filter(k => k.startsWith("nodes/")).map(k => k.split("/")[1]));
    robots[name].dirty = true;
  }
  for (const k of keys) robot(k.split("/")[1]);  // a robot alive before its first sample has its card
}

// ------------------------------------------------------------------ plotting
function canvas(id) {
  const c = document.getElementById(id); const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== w * devicePixelRatio) { c.width = w * devicePixelRatio; c.height = h * devicePixelRatio; }
  const g = c.getContext("2d"); g.setTransform(devicePixelRatio, 0, 0, devicePixelRatio, 0, 0); g.clearRect(0, 0, w, h);
  return {g, w, h};
}

function ticks(lo, hi, n) {  // "nice" tick values in [lo, hi]
  const step0 = (hi - lo) / Math.max(n, 1), mag = 10 ** Math.floor(Math.log10(step0));
  const step = [1, 2, 5, 10].map(x => x * mag).find(x => x >= step0) || step0;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-12 * step; v += step) out.push(+v.toPrecision(12));
  return out;
}

function legend(id, items) {
  const box = document.getElementById(id);
  const key = items.map(i => i.label + i.color).join("|");
  if (box.dataset.key === key) return;
  box.dataset.key = key;
  box.replaceChildren(...items.map(i => el("span", {className: "item"},
    el("span", {className: "swatch" + (i.dash ? " dashed" : ""), style: `border-color:${i.color}`}), i.label)));
}

function windowOf(r) {
  const end = view.paused && view.end !== null ? view.end : r.t;
  return [end - view.span, end];
}

// series: [{label, color, pts: [[t, v]…], dash}]; hlines: [{v, label, color, dash}]
function plot(id, series, hlines, opts, r) {
  const {g, w, h} = canvas(id);
  legend("legend-" + id, [...series, ...hlines]);
  const [t0, t1] = windowOf(r);
  const L = 46, R = 6, T = 6, B = 20;
  let lo = Infinity, hi = -Infinity;
  for (const s of series) for (const [t, v] of s.pts) if (t >= t0 && t <= t1 && num(v) && (!opts.log || v > 0)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  for (const l of hlines) if (num(l.v) && lo <= hi) { lo = Math.min(lo, l.v); hi = Math.max(hi, l.v); }
  if (!(lo <= hi)) { g.fillStyle = "#999"; g.font = "11px sans-serif"; g.fillText("no data in this window", L + 8, h / 2); return; }
  if (opts.log) { lo = Math.log10(Math.max(lo, 1e-3)); hi = Math.log10(Math.max(hi, 1e-3)); }
  if (!(hi > lo)) { hi = lo + 1; }
  const pad = 0.05 * (hi - lo); lo -= pad; hi += pad;
  const X = t => L + (w - L - R) * (t - t0) / (t1 - t0);
  const Y = v => T + (h - T - B) * (1 - ((opts.log ? Math.log10(Math.max(v, 1e-3)) : v) - lo) / (hi - lo));
  g.font = "10px sans-serif"; g.strokeStyle = "#eee"; g.fillStyle = "#666"; g.lineWidth = 1;
  for (const v of ticks(lo, hi, 4)) {
    const y = T + (h - T - B) * (1 - (v - lo) / (hi - lo));
    g.beginPath(); g.moveTo(L, y); g.lineTo(w - R, y); g.stroke();
    g.fillText(opts.log ? (10 ** v).toPrecision(2) : +v.toPrecision(4) + "", 2, y + 3);
  }
  for (const t of ticks(t0, t1, 5)) {
    const x = X(t); g.beginPath(); g.moveTo(x, T); g.lineTo(x, h - B); g.stroke();
    g.fillText(+t.toPrecision(6) + "", x - 10, h - 6);
  }
  g.fillText("t (s)", w - R - 24, h - 6);
  g.save(); g.beginPath(); g.rect(L, T, w - L - R, h - T - B); g.clip();
  for (const l of hlines) { if (!num(l.v)) continue; g.strokeStyle = l.color; g.setLineDash(l.dash ? [5, 3] : []);
    g.beginPath(); g.moveTo(L, Y(l.v)); g.lineTo(w - R, Y(l.v)); g.stroke(); }
  g.setLineDash([]); g.lineWidth = 1.3;
  for (const s of series) {
    g.strokeStyle = s.color; g.setLineDash(s.dash ? [4, 2] : []); g.beginPath(); let on = false;
    for (const [t, v] of s.pts) { if (t < t0 - 1 || t > t1 + 1 || !num(v)) { on = false; continue; }
      on ? g.lineTo(X(t), Y(v)) : g.moveTo(X(t), Y(v)); on = true; }
    g.stroke();
  }
  const stop = r.stop;
  if (stop && stop.t >= t0 && stop.t <= t1) {  // the stop's moment on every time axis
    g.strokeStyle = stop.kind === "estop" ? "#c00" : "#e69500"; g.setLineDash([2, 2]); g.lineWidth = 2;
    g.beginPath(); g.moveTo(X(stop.t), T); g.lineTo(X(stop.t), h - B); g.stroke();
  }
  g.restore(); g.setLineDash([]);
}

function drawPath(r) {
  const id = "path-" + r.name;
  const {g, w, h} = canvas(id);
  legend("legend-" + id, [{label: "plan", color: "#999"}, {label: "estimate", color: COLORS[0]},
                          {label: "plant (HIL)", color: COLORS[1]}, {label: "pulleys", color: "#c33"}]);
  const s = (r.size || 0.5) * 1.15; const sc = Math.min(w, h) / (2 * s);
  const X = p => w / 2 + p[0] * sc, Y = p => h / 2 - p[1] * sc;
  g.strokeStyle = "#eee"; g.beginPath(); g.moveTo(0, h / 2); g.lineTo(w, h / 2); g.moveTo(w / 2, 0); g.lineTo(w / 2, h); g.stroke();
  if (r.pulleys) { g.fillStyle = "#c33"; for (const p of r.pulleys) { g.beginPath(); g.arc(X(p), Y(p), 4, 0, 7); g.fill(); }
    g.strokeStyle = "#ddd"; g.beginPath(); r.pulleys.forEach((p, i) => i ? g.lineTo(X(p), Y(p)) : g.moveTo(X(p), Y(p))); g.closePath(); g.stroke(); }
  const [t0, t1] = windowOf(r);
  const pts = r.path.filter(row => row[0] >= t0 && row[0] <= t1);
  for (const [j, col, lw] of [[1, "#999", 3], [3, COLORS[1], 1.5], [2, COLORS[0], 1]]) {
    g.strokeStyle = col; g.lineWidth = lw; g.beginPath(); let on = false;
    for (const row of pts) { const p = row[j]; if (!p) { on = false; continue; } on ? g.lineTo(X(p), Y(p)) : g.moveTo(X(p), Y(p)); on = true; }
    g.stroke();
  }
  g.lineWidth = 1; g.fillStyle = "#666"; g.font = "10px sans-serif"; g.fillText(`±${fix(s, 2)} m`, 4, 12);
}

function zoomable(cv) {  // wheel: zoom the time window; drag (paused): pan; double-click: live, 6 s
  cv.addEventListener("wheel", ev => { ev.preventDefault();
    view.span = Math.min(KEEP, Math.max(0.2, view.span * (ev.deltaY > 0 ? 1.25 : 0.8))); redrawAll(); }, {passive: false});
  let drag = null;
  cv.addEventListener("mousedown", ev => { if (view.paused) drag = {x: ev.clientX, end: view.end}; });
  window.addEventListener("mouseup", () => { drag = null; });
  cv.addEventListener("mousemove", ev => { if (!drag) return;
    view.end = drag.end - (ev.clientX - drag.x) * view.span / cv.clientWidth; redrawAll(); });
  cv.addEventListener("dblclick", () => { view.span = 6; setPaused(false); });
}

function setPaused(p) {
  view.paused = p;
  view.end = p ? Math.max(0, ...Object.values(robots).map(r => r.t)) : null;
  document.getElementById("pause").textContent = p ? "▶ live" : "❚❚ pause";
  document.getElementById("viewinfo").textContent = p ? "paused: drag to pan, wheel to zoom" : "live";
  redrawAll();
}
function redrawAll() { for (const r of Object.values(robots)) r.dirty = true; }

function render() {
  document.getElementById("total").textContent = total + " samples";
  document.getElementById("span").textContent = `window ${view.span.toPrecision(2)} s`;
  for (const r of Object.values(robots)) {
    if (!r.dirty) continue; r.dirty = false;
    try { draw(r); } catch (e) { console.warn("robot", r.name, e); }  // one robot's data never stops the page
  }
  requestAnimationFrame(render);
}

function draw(r) {
  drawPath(r);
  const cab = Object.keys(r.cables).sort().map((k, i) => ({label: k, color: COLORS[i % COLORS.length], pts: r.cables[k], dash: k[0] === "b"}));
  plot("cables-" + r.name, cab, [{v: 0, label: "0 N", color: "#000"}, {v: r.margin, label: "margin", color: "#d33", dash: true}], {}, r);
  const frc = Object.keys(r.forces).sort().map((k, i) => ({label: "fm" + k, color: COLORS[i % COLORS.length], pts: r.forces[k]}));
  plot("forces-" + r.name, frc, [{v: 0, label: "0 N", color: "#000"}], {}, r);
  plot("err-" + r.name, [{label: "|p̂ − p_true| estimator", color: COLORS[0], pts: r.err},
                         {label: "|p̂ − plan| tracking", color: COLORS[1], pts: r.track}], [], {log: true}, r);
  if (!view.paused) {
    document.getElementById("samples-" + r.name).textContent = r.samples;
    document.getElementById("t-" + r.name).textContent = r.t.toFixed(3);
  }
  const tm = r.timing;
  if (tm) document.getElementById("timing-" + r.name).textContent =
    `period p50/p99/max ${f0(tm.period_p50_us)}/${f0(tm.period_p99_us)}/${f0(tm.period_max_us)} µs\n` +
    `compute p50/p99 ${f0(tm.compute_p50_us)}/${f0(tm.compute_p99_us)} µs\nmisses ${f0(tm.misses)}, cycles ${f0(tm.cycles)}, telemetry dropped ${f0(tm.telemetry_dropped)}`;
  const st = r.state;
  const mode = r.summary ? "ended" : r.stop && r.stop.kind === "estop" ? "e-stopped" : st ? (MODE[st.mode] || "–") : "–";
  if (st || r.summary) document.getElementById("state-" + r.name).textContent =
    `mode ${mode}  plan τ ${fix(st && st.tau, 3)} s  guard s ${fix(st && st.guard_s, 2)}` +
    (r.truthMsg ? `\ntruth: min tension ${fix(r.truthMsg.min_tension, 2)} N, slack events ${f0(r.truthMsg.slack_events)}` : "");
  drawNodes(r);
}

function drawNodes(r) {
  const rows = [];
  const final = r.summary && r.summary.node_states && typeof r.summary.node_states === "object" ? r.summary : null;
  const ids = new Set([...Object.keys(r.nodes), ...(final ? Object.keys(final.node_states) : [])]);
  for (const id of [...ids].sort()) {
    const n = r.nodes[id] || {};
    let name, fault;
    if (final && id in final.node_states) {  // the run's end: what the nodes last reported
      name = str(final.node_states[id]); fault = final.node_faults ? final.node_faults[id] : null;
    } else {
      name = Number.isInteger(n.state) && STATE[n.state] ? STATE[n.state] : str(n.state);
      fault = Number.isInteger(n.fault) ? (n.fault ? FAULT[n.fault] || String(n.fault) : null) : n.fault;
    }
    const idx = STATE.indexOf(name);
    const silent = r.nodeAlive && r.nodeAlive.size && !r.nodeAlive.has(String(id)) && !final;
    const safe = idx >= 0 && name !== "ENABLED" ? " (safe)" : "";
    if (rows.length) rows.push(el("br"));
    rows.push(el("span", {className: "badge" + (idx < 0 ? "" : " s" + idx) + (silent ? " silent" : "")},
                 `node ${String(id)} ${name}${fault && fault !== "NONE" ? " " + str(fault) : ""}${safe}${silent ? " silent" : ""}`),
              ` lm ${num(n.lm) ? (1e3 * n.lm).toFixed(2) : "–"} mm`);
  }
  document.getElementById("nodes-" + r.name).replaceChildren(...(rows.length ? rows : ["–"]));
}

// ------------------------------------------------------------------ wiring
document.getElementById("pause").addEventListener("click", () => setPaused(!view.paused));
fetch("/api/status").then(x => x.json()).then(s => {
  const w = document.getElementById("waiting");
  if (w && s.zenoh) w.textContent = `Waiting for telemetry on cableloop/** — zenoh ${s.zenoh}.`;
}).catch(() => {});

const es = new EventSource("/events");
es.onopen = () => document.getElementById("conn").textContent = "live";
es.onerror = () => document.getElementById("conn").textContent = "disconnected (retrying)";
es.onmessage = ev => {
  let batch;
  try { batch = JSON.parse(ev.data); } catch (e) { console.warn("batch", e); return; }
  for (const item of Array.isArray(batch) ? batch : []) {
    try { handle(item); } catch (e) { console.warn("sample", e); }
  }
};
requestAnimationFrame(render);
