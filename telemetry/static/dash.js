// cableloop dashboard: one card per robot, fed by /events (Server-Sent Events, JSON batches).
"use strict";
const robots = {};
let total = 0;
const N = 600;  // points per trace (6 s at 100 Hz)
const STATE = ["BOOT", "READY", "ENABLED", "FAULT"];

function el(tag, attrs, html) { const e = document.createElement(tag); Object.assign(e, attrs || {}); if (html) e.innerHTML = html; return e; }

function card(name) {
  const root = document.getElementById("robots");
  if (!Object.keys(robots).length) root.innerHTML = "";
  const c = el("div", {className: "robot", id: "robot-" + name});
  c.innerHTML = `<h2>${name} <span class="kv" id="alive-${name}"></span></h2>
  <div class="grid">
    <div class="panel"><h3>end-effector path: plan (grey), estimate (blue), truth (orange), pulleys</h3><canvas id="path-${name}"></canvas></div>
    <div class="panel"><h3>cable tensions (N), Eq. 10 predicted; zero and margin lines</h3><canvas id="cables-${name}"></canvas></div>
    <div class="panel"><h3>actuator forces fm (N)</h3><canvas id="forces-${name}"></canvas></div>
    <div class="panel"><h3>estimator error |p̂ − p_true| (blue) and tracking |p̂ − plan| (orange), µm, log</h3><canvas id="err-${name}"></canvas></div>
    <div class="panel"><h3>loop timing</h3><div class="kv" id="timing-${name}">–</div>
      <h3>state</h3><div class="kv" id="state-${name}">–</div>
      <div>samples <span id="samples-${name}">0</span>, t = <span id="t-${name}">–</span> s</div></div>
    <div class="panel"><h3>nodes</h3><div id="nodes-${name}">–</div><h3>events</h3><div class="events" id="events-${name}"></div></div>
  </div>`;
  root.appendChild(c);
  return {name, samples: 0, t: 0, plan: [], est: [], truth: [], cables: [], forces: [], err: [], track: [],
          margin: 0, pulleys: null, lastTruth: null, nodes: {}, dirty: true};
}

function robot(name) { return robots[name] || (robots[name] = card(name)); }
function push(a, v) { a.push(v); if (a.length > N) a.shift(); }

function handle(item) {
  const k = item.key, m = item.msg;
  if (k === "alive") { showAlive(m); return; }
  const parts = k.split("/");
  const r = robot(parts[1]); const kind = parts.slice(2).join("/");
  r.samples++; total++; r.dirty = true;
  if (typeof m.t === "number") r.t = Math.max(r.t, m.t);
  if (kind === "state") {
    push(r.plan, m.p_plan); push(r.est, m.p_est);
    if (r.lastTruth && m.p_est) push(r.err, [m.t, 1e6 * dist(m.p_est, r.lastTruth)]);
    if (m.p_est && m.p_plan) push(r.track, [m.t, 1e6 * dist(m.p_est, m.p_plan)]);
    r.state = m;
  } else if (kind === "cables") { push(r.cables, [m.t, m.fa, m.fb]); r.margin = m.margin; }
  else if (kind.startsWith("actuators/")) { r.nodes[m.node] = m; if (m.node === 1) r._f = {}; (r._f = r._f || {})[m.node] = m.fm;
    if (Object.keys(r._f).length === Object.keys(r.nodes).length) push(r.forces, [m.t, Object.values(r._f)]); }
  else if (kind === "sim/truth") { r.lastTruth = m.p; push(r.truth, m.p); r.truthMsg = m; }
  else if (kind === "timing") { r.timing = m; }
  else if (kind === "events") { addEvent(r, m); }
  else if (kind === "config") { const c = m.config; r.margin = c.control.tension_margin; r.kind = c.mechanism.kind; r.size = c.mechanism.size; r.pulleys = pulleys(c); }
}

function dist(a, b) { let s = 0; for (let i = 0; i < a.length; i++) s += (a[i] - b[i]) ** 2; return Math.sqrt(s); }

function pulleys(c) {
  const m = c.mechanism;
  if (m.pulleys_a && m.pulleys_b) return m.pulleys_a.concat(m.pulleys_b);
  const s = m.size;
  if (m.kind === "planar") return [[s, s], [-s, s], [-s, -s], [s, -s]];
  return [[s, 0, 0], [-s, 0, 0], [0, s, 0], [0, -s, 0], [0, 0, s], [0, 0, -s]];
}

function addEvent(r, m) {
  const box = document.getElementById("events-" + r.name);
  const line = el("div", {className: m.kind === "estop" ? "estop" : ""},
    `${m.t.toFixed(3)} ${m.kind} ${escapeHtml(JSON.stringify(m.info))}`);
  box.prepend(line);
}
function escapeHtml(s) { return s.replace(/[&<>]/g, c => ({"&": "&amp;", "<": "&lt;", ">": "&gt;"}[c])); }

function showAlive(keys) {
  for (const name of Object.keys(robots)) {
    const mine = keys.filter(k => k.split("/")[1] === name).map(k => k.split("/").slice(2).join("/"));
    document.getElementById("alive-" + name).textContent = mine.length ? "up: " + mine.join(", ") : "(no liveliness)";
  }
  for (const k of keys) robot(k.split("/")[1]);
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
      `compute p50/p99 ${f0(tm.compute_p50_us)}/${f0(tm.compute_p99_us)} µs\nmisses ${tm.misses}, cycles ${tm.cycles}, telemetry dropped ${tm.telemetry_dropped}`;
    const st = r.state;
    if (st) document.getElementById("state-" + r.name).textContent =
      `mode ${["disabled", "force", "hold"][st.mode]}  plan τ ${st.tau.toFixed(3)} s  guard s ${st.guard_s.toFixed(2)}` +
      (r.truthMsg ? `\ntruth: min tension ${r.truthMsg.min_tension.toFixed(2)} N, slack events ${r.truthMsg.slack_events}` : "");
    document.getElementById("nodes-" + r.name).innerHTML = Object.values(r.nodes).map(n =>
      `<span class="badge s${n.state}">node ${n.node} ${STATE[n.state] || n.state}${n.fault ? " fault " + n.fault : ""}</span> lm ${(1e3 * n.lm).toFixed(2)} mm`).join("<br>");
  }
  requestAnimationFrame(render);
}
function f0(v) { return v == null ? "–" : v.toFixed(0); }

const es = new EventSource("/events");
es.onopen = () => document.getElementById("conn").textContent = "live";
es.onerror = () => document.getElementById("conn").textContent = "disconnected (retrying)";
es.onmessage = ev => { for (const item of JSON.parse(ev.data)) handle(item); };
requestAnimationFrame(render);
