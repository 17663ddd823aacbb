// main.js - physarum-web's page: one FoxClient (proto.js) to the bridge that served it,
// the live view (view.js), steering (steer.js), run control and parameters
// (controls.js), plots (plots.js) and the status bar.
//
// window.physarum exposes what the page measured (frames drawn, the latency from the
// daemon's publication of a frame to its drawing here) and its view, for the tests
// (tests/web/browser_test.py) and for anyone curious.

import { FoxClient } from "./proto.js";
import { View } from "./view.js";
import { Steer } from "./steer.js";
import { runControls, Params } from "./controls.js";
import { Plot } from "./plots.js";

const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get("token");

const view = new View($("flux"), $("overlay"));
const state = { blobs: [], stimuli: [], trails: new Map(), trailStep: -Infinity, drag: null,
                dragId: null, status: null, bridge: null, lastTele: 0 };
// Anyone on the LCM group may send BLOBS, and the bridge relays what it checks: forged
// ones with new ids in each and a step far ahead (1e15) left 39,169 trails in 10 s, none
// ever old enough to go, and a step repeated grew one trail for ever. So the trails are
// bounded in number and length, and start again when the step goes back (a reset, or
// the daemon's own messages after a forged one ahead).
const TRAILS_MAX = 512, TRAIL_POINTS_MAX = 2048;
const stats = { frames: 0, latencies: [], toBridge: [], toPage: [], received: 0 };
let client = null;

// ---- replies and errors -------------------------------------------------------------

function log(text, cls) {
  const li = document.createElement("li");
  li.textContent = text;
  if (cls) li.className = cls;
  const ol = $("log");
  ol.prepend(li);
  while (ol.children.length > 60) ol.lastChild.remove();
}

let errorTimer = null;
function showError(text) {
  const e = $("error");
  e.textContent = text;
  e.hidden = false;
  clearTimeout(errorTimer);
  errorTimer = setTimeout(() => (e.hidden = true), 6000);
}

// send makes one request through the command service. label: what to log (null: quiet
// unless it fails). Resolves to the reply, or null when there is none.
async function send(request, label) {
  try {
    const r = await client.call(request);
    if (r.ok) {
      if (label) log(`${label}: ok${r.stimulus !== undefined ? `, stimulus ${r.stimulus}` : ""}` +
                     ` (step ${r.step})`, "ok");
    } else {
      const text = `${label || request.cmd}: ${r.error}: ${r.message}`;
      log(text, "err");
      showError(text);
    }
    return r;
  } catch (e) {
    const text = `${label || request.cmd}: ${e.message}`;
    log(text, "err");
    showError(text);
    return null;
  }
}

// ---- telemetry ----------------------------------------------------------------------

const plots = {};
function makePlots() {
  const p = $("plots");
  plots.count = new Plot(p, "blobs", "", "#1a5fd0");
  plots.speed = new Plot(p, "largest blob: speed", "cells/step", "#c2185b");
  plots.area = new Plot(p, "largest blob: area", "cells", "#2e7d32");
  plots.rate = new Plot(p, "steps/s", "", "#555");
  plots.lit = new Plot(p, "lit fraction of the trail (with a light on)", "", "#b58900");
}

function trailSteps() {
  return Math.max(10, Number($("trail-steps").value) || 1000);
}

function onBlobs(m) {
  state.blobs = m.blobs;
  const keep = trailSteps();
  if (m.step < state.trailStep) state.trails.clear();
  state.trailStep = m.step;
  for (const b of m.blobs) {
    if (!state.trails.has(b.id) && state.trails.size >= TRAILS_MAX) continue;
    const t = state.trails.get(b.id) || [];
    t.push({ x: b.cx, y: b.cy, step: m.step });
    while (t.length && t[0].step < m.step - keep) t.shift();
    if (t.length > TRAIL_POINTS_MAX) t.splice(0, t.length - TRAIL_POINTS_MAX);
    state.trails.set(b.id, t);
  }
  for (const [id, t] of state.trails)
    if (!t.length || t[t.length - 1].step < m.step - keep) state.trails.delete(id);
  plots.count.add(m.nblobs);
  const big = m.blobs.reduce((a, b) => (!a || b.count > a.count ? b : a), null);
  if (big) {
    plots.speed.add(Math.hypot(big.vx, big.vy));
    plots.area.add(big.area);
  }
  setStep(m.step);
  redraw();
}

// litFraction: the share of the frame's trail lying under a light, as the page sees it.
function litFraction(f) {
  const lights = state.stimuli.filter((s) => s.kind === "light");
  if (!lights.length || !f) return NaN;
  let all = 0, lit = 0;
  for (let py = 0; py < f.h; py++)
    for (let px = 0; px < f.w; px++) {
      const v = f.raw[py * f.w + px];
      if (!v) continue;
      const x = f.x0 + (px + 0.5) * f.ds - 0.5, y = f.y0 + (py + 0.5) * f.ds - 0.5;
      all += v;
      if (lights.some((s) => underLight(s, x, y))) lit += v;
    }
  return all ? lit / all : 0;
}

function underLight(s, x, y) {
  if (s.shape === "rect") return x >= s.x && x < s.x + s.w && y >= s.y && y < s.y + s.h;
  if (s.shape === "disc") return Math.hypot(x - s.x, y - s.y) <= s.r;
  return false;
}

function onFlux(m, recvNs) {
  view.setFrame(m);
  // Drawn: the latency from the daemon's publication (utime) to now.
  const now = performance.timeOrigin + performance.now();
  const utime = Number(view.frame?.meta.utime);
  if (utime > 0) {
    // in all, and in two parts: daemon -> bridge (its receive time) and bridge -> drawn
    stats.latencies.push(now - utime / 1000);
    stats.toBridge.push(Number(recvNs) / 1e6 - utime / 1000);
    stats.toPage.push(now - Number(recvNs) / 1e6);
    for (const a of [stats.latencies, stats.toBridge, stats.toPage]) if (a.length > 2000) a.shift();
  }
  stats.frames++;
  const s = [...stats.latencies.slice(-50)].sort((a, b) => a - b);
  if (s.length) $("st-latency").textContent = `${s[s.length >> 1].toFixed(1)} ms`;
  if (view.frame) setStep(view.frame.meta.sim_step);
  if (stats.frames % 5 === 0) plots.lit.add(litFraction(view.frame));
}

function onStatus(m) {
  state.status = m;
  $("st-mode").textContent = m.mode;
  $("st-rate").textContent = m.steps_per_s.toFixed(0);
  $("st-clients").textContent = m.clients;
  plots.rate.add(m.steps_per_s);
  setStep(m.step);
}

let shownStep = -1;
function setStep(step) {
  if (step >= shownStep || state.status?.mode !== "running") {
    shownStep = step;
    $("st-step").textContent = step;
  }
}

function onMessage(topic, m, recvNs) {
  stats.received++;
  state.lastTele = Date.now();
  switch (topic) {
    case "/physarum/flux": onFlux(m, recvNs); break;
    case "/physarum/walls": view.setWalls(m); redraw(); break;
    case "/physarum/blobs": onBlobs(m); break;
    case "/physarum/stimuli": state.stimuli = m.items; redraw(); break;
    case "/physarum/status": onStatus(m); break;
    case "/physarum/bridge":
      state.bridge = m;
      $("st-browsers").textContent = m.browsers;
      break;
    case "/physarum/events":
      if (m.result !== "ok" && m.client !== "physarum-web") log(`event: ${m.command} by ${m.client}: ${m.result} ${m.message}`, "err");
      break;
    default: break;
  }
}

function redraw() {
  view.drawFlux();
  view.drawOverlay(state);
}

// The status bar's telemetry light: live while something arrived in the last 2 s.
setInterval(() => {
  const age = (Date.now() - state.lastTele) / 1000;
  const el = $("st-tele");
  const live = client && state.lastTele && age < 2;
  el.textContent = live ? "telemetry live" : state.lastTele ? `no telemetry for ${age.toFixed(0)} s` : "no telemetry";
  el.className = "pill " + (live ? "good" : "bad");
  for (const p of Object.values(plots)) p.draw();
}, 500);

// ---- start --------------------------------------------------------------------------

const params = new Params($("params"), { send, get client() { return client; } });

async function onOpen(c) {
  $("st-conn").textContent = "connected";
  $("st-conn").className = "pill good";
  $("st-readonly").hidden = c.info?.metadata?.read_only !== "true";
  const st = await send({ cmd: "status" }, null);
  if (st && st.ok) {
    view.setLattice(st.width, st.height);
    $("reset-seed").value = st.seed;
    $("rate-v").value = st.rate;
    onStatus({ mode: st.mode, steps_per_s: state.status?.steps_per_s ?? 0, clients: st.clients, step: st.step });
  }
  await params.load();
  window.physarum.ready = true;
  redraw();
}

function connect() {
  if (!token) {
    $("st-conn").textContent = "no token";
    showError("Open the URL physarum-web printed at start: it carries the token (?token=...).");
    return;
  }
  const proto = location.protocol === "https:" ? "wss" : "ws";
  client = new FoxClient(`${proto}://${location.host}/?token=${encodeURIComponent(token)}`, {
    open: onOpen,
    message: onMessage,
    status: (m) => {
      if (m.level >= 1) log(`bridge: ${m.message}`, m.level === 2 ? "err" : "");
    },
    close: () => {
      $("st-conn").textContent = "disconnected";
      $("st-conn").className = "pill bad";
      window.physarum.ready = false;
      client = null;
      setTimeout(connect, 2000); // the bridge may come back (a new token means a new URL)
    },
  });
  for (const t of ["/physarum/flux", "/physarum/walls", "/physarum/blobs", "/physarum/stimuli",
                   "/physarum/status", "/physarum/events", "/physarum/bridge"])
    client.subscribe(t);
}

window.physarum = { view, state, stats, ready: false, send: (r) => send(r, null),
                    onBlobs }; // onBlobs: what a BLOBS message does, for the tests
makePlots();
runControls({ send, onReset: () => { state.trails.clear(); state.trailStep = -Infinity; } });
new Steer($("viewport"), { view, state, send, redraw,
                           weight: () => Number($("light-weight").value) || 0.5 });
$("palette").onchange = (e) => { view.setPalette(e.target.value); redraw(); };
$("stretch").onchange = (e) => { view.stretch = e.target.checked; view.setPalette(view.palette); redraw(); };
$("fit").onclick = () => { view.fit(); redraw(); };
$("trail-steps").onchange = () => state.trails.clear();
for (const k of Object.keys(view.show))
  $(`ov-${k}`).onchange = (e) => {
    view.show[k] = e.target.checked;
    redraw();
  };
window.addEventListener("resize", () => { view.resize(); redraw(); });
setInterval(() => client && params.refresh(), 2000);
connect();
