// cableloop dashboard: one card per robot, fed by /events (Server-Sent Events, JSON batches).
// Everything from the network is data: it reaches the page as text (textContent) or numbers
// drawn on canvases, never as markup.
"use strict";
const robots = {};
let total = 0;
const N = 600;  // points per trace (6 s at 100 Hz)
const MAX_ROBOTS = 32;  // cards kept: a new robot beyond removes the least recently heard of
const STATE = ["BOOT", "READY", "ENABLED", "FAULT"];
const ROBOT = /^[A-Za-z0-9_.-]{1,64}$/;

function el(tag, props, ...children) {
  const e = document.createElement(tag);
  Object.assign(e, props || {});
  for (const c of children) e.append(c);  // strings become text nodes
  return e;
}
const num = v => typeof v === "number" && Number.isFinite(v);
const fix = (v, d) => num(v) ? v.toFixed(d) : "–";

function card(name) {
  const root = document.getElementById("robots");
  if (!Object.keys(robots).length) root.replaceChildren();
  const canvasPanel = (title, kind) => el("div", {className: "panel"}, el("h3", {}, title),
                                          el("canvas", {id: `${kind}-${name}`}));
  const c = el("div", {className: "robot", id: "robot-" + name},
    el("h2", {}, name, " ", el("span", {className: "kv", id: "alive-" + name})),
    el("div", {className: "grid"},
      canvasPanel("end-effector path: plan (grey), estimate (blue), truth (orange), pulleys", "path"),
      canvasPanel("cable tensions (N), Eq. 10 predicted; zero and margin lines", "cables"),
      canvasPanel("actuator forces fm (N)", "forces"),
      canvasPanel("estimator error |p̂ − p_true| (blue) and tracking |p̂ − plan| (orange), µm, log", "err"),
      el("div", {className: "panel"}, el("h3", {}, "loop timing"), el("div", {className: "kv", id: "timing-" + name}, "–"),
        el("h3", {}, "state"), el("div", {className: "kv", id: "state-" + name}, "–"),
        el("div", {}, "samples ", el("span", {id: "samples-" + name}, "0"), ", t = ", el("span", {id: "t-" + name}, "–"), " s")),
      el("div", {className: "panel"}, el("h3", {}, "nodes"), el("div", {id: "nodes-" + name}, "–"),
        el("h3", {}, "events"), el("div", {className: "events", id: "events-" + name}))));
  root.appendChild(c);
  return {name, samples: 0, t: 0, plan: [], est: [], truth: [], cables: [], forces: [], err: [], track: [],
          margin: 0, pulleys: null, lastTruth: null, nodes: {}, dirty: true, heard: 0};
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
function push(a, v) { a.push(v); if (a.length > N) a.shift(); }
const point = v => Array.isArray(v) && v.length >= 2 && v.every(num) ? v : null;

function handle(item) {
  const k = item.key, m = item.msg;
  if (typeof k !== "string" || !m || typeof m !== "object") return;
  if (k === "alive") { if (Array.isArray(m)) showAlive(m); return; }
  const parts = k.split("/");
  const r = robot(parts[1]); const kind = parts.slice(2).join("/");
  if (!r) return;
  r.samples++; total++; r.dirty = true;
  if (typeof m.t === "number") r.t = Math.max(r.t, m.t);
  if (!num(m.t)) return;
  if (kind === "state") {
    const plan = point(m.p_plan), est = point(m.p_est);
    push(r.plan, plan); push(r.est, est);
    if (r.lastTruth && est) push(r.err, [m.t, 1e6 * dist(est, r.lastTruth)]);
    if (est && plan) push(r.track, [m.t, 1e6 * dist(est, plan)]);
    r.state = m;
  } else if (kind === "cables") { push(r.cables, [m.t, nums(m.fa), nums(m.fb)]); if (num(m.margin)) r.margin = m.margin; }
  else if (kind.startsWith("actuators/")) {
    if (!Number.isInteger(m.node) || m.node < 1 || m.node > 3) return;
    r.nodes[m.node] = m; if (m.node === 1) r._f = {}; (r._f = r._f || {})[m.node] = num(m.fm) ? m.fm : null;
    if (Object.keys(r._f).length === Object.keys(r.nodes).length) push(r.forces, [m.t, Object.values(r._f)]); }
  else if (kind === "sim/truth") { const p = point(m.p); if (p) { r.lastTruth = p; push(r.truth, p); } r.truthMsg = m; }
  else if (kind === "timing") { r.timing = m; }
  else if (kind === "events") { addEvent(r, m); }
  else if (kind === "config") { const c = m.config || {}, mech = c.mechanism || {};
    if (num((c.control || {}).tension_margin)) r.margin = c.control.tension_margin;
    if (num(mech.size)) r.size = mech.size; r.pulleys = pulleys(mech); }
}
const nums = v => Array.isArray(v) ? v.map(x => num(x) ? x : null) : [];

function dist(a, b) { let s = 0; for (let i = 0; i < a.length; i++) s += (a[i] - b[i]) ** 2; return Math.sqrt(s); }

function pulleys(m) {
  if (Array.isArray(m.pulleys_a) && Array.isArray(m.pulleys_b)) return m.pulleys_a.concat(m.pulleys_b).map(point).filter(p => p);
  const s = m.size;
  if (!num(s)) return null;
  if (m.kind === "planar") return [[s, s], [-s, s], [-s, -s], [s, -s]];
  return [[s, 0, 0], [-s, 0, 0], [0, s, 0], [0, -s, 0], [0, 0, s], [0, 0, -s]];
}

function addEvent(r, m) {
  const box = document.getElementById("events-" + r.name);
  box.prepend(el("div", {className: m.kind === "estop" ? "estop" : ""},
                 `${fix(m.t, 3)} ${String(m.kind)} ${JSON.stringify(m.info)}`));
  while (box.childElementCount > 200) box.lastElementChild.remove();
}

function showAlive(keys) {
  keys = keys.filter(k => typeof k === "string");
  for (const name of Object.keys(robots)) {
    const mine = keys.filter(k => k.split("/")[1] === name).map(k => k.split("/").slice(2).join("/"));
    document.getElementById("alive-" + name).textContent = mine.length ? "up: " + mine.join(", ") : "(no liveliness)";
  }
  for (const k of keys) robot(k.split("/")[1]);  // a robot alive before its first sample has its card
}

function canvas(id) {
  const c = document.getElementById(id); const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== w * devicePixelRatio) { c.width = w * devicePixelRatio; c.height = h * devicePixelRatio; }
  const g = c.getContext("2d"); g.setTransform(devicePixelRatio, 0, 0, devicePixelRatio, 0, 0); g.clearRect(0, 0, w, h);
  return {g, w, h};
}

function drawPath(r) {
  const {g, w, h} = canvas("path-" + r.name);
  const s = (r.size || 0.5) * 1.15; const sc = Math.min(w, h) / (2 * s);
  const X = p => w / 2 + p[0] * sc, Y = p => h / 2 - p[1] * sc;
  if (r.pulleys) { g.fillStyle = "#c33"; for (const p of r.pulleys) { g.beginPath(); g.arc(X(p), Y(p), 4, 0, 7); g.fill(); }
    g.strokeStyle = "#ddd"; g.beginPath(); r.pulleys.forEach((p, i) => i ? g.lineTo(X(p), Y(p)) : g.moveTo(X(p), Y(p))); g.closePath(); g.stroke(); }
  for (const [tr, col, lw] of [[r.plan, "#999", 3], [r.truth, "#f80", 1.5], [r.est, "#15c", 1]]) {
    g.strokeStyle = col; g.lineWidth = lw; g.beginPath();
    tr.forEach((p, i) => p && (i ? g.lineTo(X(p), Y(p)) : g.moveTo(X(p), Y(p)))); g.stroke();
  }
  g.lineWidth = 1;
}

function series(id, rows, getters, opts) {
  const {g, w, h} = canvas(id);
  if (!rows.length) return;
  let lo = Infinity, hi = -Infinity;
  for (const row of rows) for (const f of getters) for (const v of [].concat(f(row))) if (v != null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  for (const v of (opts.lines || [])) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (opts.log) { lo = Math.max(lo, 1e-3); }
  if (!(hi > lo)) { hi = lo + 1; }
  const t0 = rows[0][0], t1 = rows[rows.length - 1][0] || t0 + 1;
  const tx = t => 30 + (w - 34) * (t - t0) / Math.max(t1 - t0, 1e-9);
  const ty = v => opts.log ? h - 12 - (h - 20) * (Math.log10(Math.max(v, lo)) - Math.log10(lo)) / (Math.log10(hi) - Math.log10(lo) || 1)
                           : h - 12 - (h - 20) * (v - lo) / (hi - lo);
  g.fillStyle = "#666"; g.font = "10px sans-serif"; g.fillText(hi.toPrecision(3), 0, 10); g.fillText(lo.toPrecision(3), 0, h - 12);
  for (const [i, v] of (opts.lines || []).entries()) { g.strokeStyle = i ? "#d33" : "#000"; g.setLineDash(i ? [4, 3] : []); g.beginPath(); g.moveTo(30, ty(v)); g.lineTo(w, ty(v)); g.stroke(); }
  g.setLineDash([]);
  const colors = ["#15c", "#f80", "#2a2", "#c2c", "#0aa", "#a60"];
  let ci = 0;
  for (const f of getters) {
    const n = [].concat(f(rows[0])).length;
    for (let j = 0; j < n; j++) {
      g.strokeStyle = colors[ci++ % colors.length]; g.beginPath();
      rows.forEach((row, i) => { const v = [].concat(f(row))[j]; if (v == null) return; i ? g.lineTo(tx(row[0]), ty(v)) : g.moveTo(tx(row[0]), ty(v)); });
      g.stroke();
    }
  }
}

function render() {
  document.getElementById("total").textContent = total + " samples";
  for (const r of Object.values(robots)) {
    if (!r.dirty) continue; r.dirty = false;
    try { draw(r); } catch (e) { console.warn("robot", r.name, e); }  // one robot's data never stops the page
  }
  requestAnimationFrame(render);
}

function draw(r) {
    drawPath(r);
    series("cables-" + r.name, r.cables, [row => row[1], row => row[2]], {lines: [0, r.margin]});
    series("forces-" + r.name, r.forces, [row => row[1]], {lines: [0]});
    const both = r.track.map((row, i) => [row[0], row[1], r.err.length ? (r.err[Math.min(i, r.err.length - 1)] || [0, null])[1] : null]);
    series("err-" + r.name, both, [row => row[2], row => row[1]], {log: true});
    document.getElementById("samples-" + r.name).textContent = r.samples;
    document.getElementById("t-" + r.name).textContent = r.t.toFixed(3);
    const tm = r.timing;
    if (tm) document.getElementById("timing-" + r.name).textContent =
      `period p50/p99/max ${f0(tm.period_p50_us)}/${f0(tm.period_p99_us)}/${f0(tm.period_max_us)} µs\n` +
      `compute p50/p99 ${f0(tm.compute_p50_us)}/${f0(tm.compute_p99_us)} µs\nmisses ${f0(tm.misses)}, cycles ${f0(tm.cycles)}, telemetry dropped ${f0(tm.telemetry_dropped)}`;
    const st = r.state;
    if (st) document.getElementById("state-" + r.name).textContent =
      `mode ${["disabled", "force", "hold"][st.mode] || "–"}  plan τ ${fix(st.tau, 3)} s  guard s ${fix(st.guard_s, 2)}` +
      (r.truthMsg ? `\ntruth: min tension ${fix(r.truthMsg.min_tension, 2)} N, slack events ${f0(r.truthMsg.slack_events)}` : "");
    const rows = [];
    for (const n of Object.values(r.nodes)) {
      const state = Number.isInteger(n.state) && STATE[n.state] ? n.state : null;
      if (rows.length) rows.push(el("br"));
      rows.push(el("span", {className: "badge" + (state === null ? "" : " s" + state)},
                   `node ${n.node} ${state === null ? String(n.state) : STATE[state]}${n.fault ? " fault " + String(n.fault) : ""}`),
                ` lm ${num(n.lm) ? (1e3 * n.lm).toFixed(2) : "–"} mm`);
    }
    document.getElementById("nodes-" + r.name).replaceChildren(...rows);
}
function f0(v) { return num(v) ? v.toFixed(0) : "–"; }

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
