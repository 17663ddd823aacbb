// fox.js - physarum-web seen by third-party clients: the Foxglove WebSocket protocol's
// own client (npm @foxglove/ws-protocol, FoxgloveClient) over the npm `ws` WebSocket.
// Run by tests/web/web_test.py against a real daemon and bridge in a private namespace.
//
//   node fox.js ping URL        one status call
//   node fox.js client URL      channels, schemas, every channel decoded, the service
//   node fox.js hostile URL     bad JSON, unknown ops, huge messages, a flood: each told,
//                               the connection and the bridge still serve
//   node fox.js admission URL   Origin, token, subprotocol checks (HTTP refusals)
//   node fox.js readonly URL    the service of a --read-only bridge
//   node fox.js full URL N      N connections admitted, the next one refused (503)
//   node fox.js load URL N SECONDS   N clients, one of which never reads; prints counts
//
// Each prints "ok: ..." per check and exits 1 at the first failure.
"use strict";
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");

const [mode, url, ...rest] = process.argv.slice(2);
const enc = new TextEncoder(), dec = new TextDecoder();
const TOPICS = {
  "/physarum/flux": "foxglove.RawImage", "/physarum/walls": "foxglove.RawImage",
  "/physarum/annotations": "foxglove.ImageAnnotations", "/physarum/blobs": "physarum.blobs_t",
  "/physarum/stimuli": "physarum.stimuli_t", "/physarum/status": "physarum.status_t",
  "/physarum/events": "physarum.event_t", "/physarum/bridge": "physarum.bridge",
};

function die(msg) {
  console.error("FAIL: " + msg);
  process.exit(1);
}
function ok(msg) {
  console.log("ok: " + msg);
}
function check(cond, msg) {
  if (!cond) die(msg);
}
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// open connects a FoxgloveClient and gathers what the server says.
function open(u, opts = {}) {
  return new Promise((resolve, reject) => {
    const ws = new WebSocket(u, [FoxgloveClient.SUPPORTED_SUBPROTOCOL], opts);
    const c = new FoxgloveClient({ ws });
    const s = { ws, c, info: null, channels: null, services: null, statuses: [], msgs: {},
                responses: {}, failures: {}, closed: false };
    ws.on("unexpected-response", (_req, res) => reject(new Error("HTTP " + res.statusCode)));
    c.on("error", (e) => { if (!s.info) reject(e); });
    c.on("close", () => { s.closed = true; });
    c.on("serverInfo", (m) => { s.info = m; });
    c.on("status", (m) => s.statuses.push(m));
    c.on("advertise", (chs) => { s.channels = chs; });
    c.on("advertiseServices", (sv) => { s.services = sv; resolve(s); });
    c.on("message", (m) => {
      (s.msgs[m.subscriptionId] = s.msgs[m.subscriptionId] || []).push(
        { t: m.timestamp, text: dec.decode(m.data) });
    });
    c.on("serviceCallResponse", (r) => { s.responses[r.callId] = r; });
    c.on("serviceCallFailure", (f) => { s.failures[f.callId] = f; });
  });
}

async function until(pred, ms, what) {
  const end = Date.now() + ms;
  while (Date.now() < end) {
    const v = pred();
    if (v) return v;
    await sleep(20);
  }
  die("timed out waiting for " + what);
}

let nextCall = 100;
// call sends one service request and waits for its response or failure.
async function call(s, payload, opts = {}) {
  const callId = nextCall++;
  const data = typeof payload === "string" ? enc.encode(payload) : enc.encode(JSON.stringify(payload));
  s.c.sendServiceCallRequest({ serviceId: opts.service ?? 1, callId,
                               encoding: opts.encoding ?? "json", data });
  await until(() => s.responses[callId] || s.failures[callId], 10000, "call " + callId);
  if (s.failures[callId]) return { failure: s.failures[callId].message };
  const r = s.responses[callId];
  check(r.encoding === "json", "response encoding is json");
  return { reply: JSON.parse(dec.decode(r.data)) };
}

// validate checks v against the subset of JSON Schema the bridge writes: type,
// properties (each present), items.
function validate(v, schema, path) {
  const t = schema.type;
  const kind = Array.isArray(v) ? "array" : v === null ? "null" : typeof v;
  const fits = t === undefined || (t === "integer" ? Number.isInteger(v)
               : t === "number" ? typeof v === "number" : t === kind);
  check(fits, `${path}: ${JSON.stringify(v)?.slice(0, 60)} is not ${t}`);
  if (t === "object" && schema.properties)
    for (const [k, sub] of Object.entries(schema.properties)) {
      if (k === "metadata" || k.endsWith("_colors") || k === "timestamp") {
        if (v[k] !== undefined) validate(v[k], sub, path + "." + k);
        continue;
      }
      check(k in v, `${path}: no property ${k}`);
      validate(v[k], sub, path + "." + k);
    }
  if (t === "array" && schema.items) v.forEach((e, i) => validate(e, schema.items, `${path}[${i}]`));
}

function meta(img) {
  const m = {};
  for (const kv of img.metadata || []) m[kv.key] = kv.value;
  return m;
}

async function clientMode() {
  const s = await open(url);
  check(s.info.capabilities.includes("services"), "serverInfo offers services");
  check(JSON.stringify(s.info.supportedEncodings) === '["json"]', "supportedEncodings json");
  ok(`serverInfo ${s.info.name}, session ${s.info.sessionId}`);
  const byTopic = {};
  for (const ch of s.channels) byTopic[ch.topic] = ch;
  for (const [topic, schemaName] of Object.entries(TOPICS)) {
    const ch = byTopic[topic];
    check(ch, "advertised " + topic);
    check(ch.schemaName === schemaName && ch.encoding === "json" &&
          ch.schemaEncoding === "jsonschema", topic + " schema name and encodings");
    ch.parsed = JSON.parse(ch.schema);
    check(ch.parsed.title === schemaName && ch.parsed.type === "object", topic + " schema title");
  }
  check(s.channels.length === Object.keys(TOPICS).length, "no other channels");
  const img = byTopic["/physarum/flux"].parsed.properties;
  for (const k of ["timestamp", "frame_id", "width", "height", "encoding", "step", "data"])
    check(img[k], "RawImage schema has " + k);
  check(img.data.contentEncoding === "base64", "RawImage data is base64");
  const ann = byTopic["/physarum/annotations"].parsed.properties;
  check(ann.circles && ann.points && ann.texts, "ImageAnnotations schema has circles, points, texts");
  ok(`${s.channels.length} channels advertised, schemas checked`);
  const svc = s.services.find((v) => v.name === "/physarum/command");
  check(svc && svc.id === 1 && svc.request.encoding === "json" &&
        JSON.parse(svc.request.schema).required.includes("cmd"), "the command service");
  ok("service /physarum/command advertised with its schemas");

  const subOf = {};
  for (const ch of s.channels) subOf[ch.topic] = s.c.subscribe(ch.id);
  // EVENTS come with a command: place an attractant through the service.
  const placed = await call(s, { cmd: "attract", x: 60, y: 60 });
  check(placed.reply && placed.reply.ok === true && Number.isInteger(placed.reply.stimulus),
        "attract through the service: " + JSON.stringify(placed));
  const stim = placed.reply.stimulus;
  ok(`attract answered ok, stimulus ${stim}`);
  for (const topic of Object.keys(TOPICS))
    await until(() => (s.msgs[subOf[topic]] || []).length > 0, 8000, "a message on " + topic);
  for (const [topic, sub] of Object.entries(subOf)) {
    const schema = byTopic[topic].parsed;
    for (const m of s.msgs[sub].slice(-3)) validate(JSON.parse(m.text), schema, topic);
    check(s.msgs[sub].every((m) => m.t > 0n), topic + " messages carry a receive time");
  }
  ok("a message on every channel, each valid against its schema");

  const last = (topic) => JSON.parse(s.msgs[subOf[topic]].at(-1).text);
  const flux = last("/physarum/flux"), fm = meta(flux);
  const px = Buffer.from(flux.data, "base64");
  check(flux.encoding === "mono8" && flux.step === flux.width &&
        px.length === flux.width * flux.height, "flux is mono8 of width x height bytes");
  check(Number(fm.scale) > 0 && fm.sim_step !== undefined && Number(fm.downsample) >= 1 &&
        fm.kind === "0", "flux metadata: scale, sim_step, downsample, kind");
  check(px.some((v) => v > 0), "flux frame is not empty");
  const walls = last("/physarum/walls");
  const wpx = Buffer.from(walls.data, "base64");
  check(walls.width === flux.width && wpx.length === walls.width * walls.height &&
        wpx[0] === 255 && wpx[Math.floor(wpx.length / 2) + Math.floor(walls.width / 2)] === 0,
        "walls image: the default world's border is wall, its middle is not");
  ok(`flux ${flux.width}x${flux.height} scale ${fm.scale}, walls image of the same geometry`);
  const blobs = last("/physarum/blobs");
  check(blobs.nblobs === blobs.blobs.length && blobs.nblobs >= 1, "blobs decode, counts agree");
  const b = blobs.blobs[0];
  check(b.cx > 0 && b.cx < 240 && b.cy > 0 && b.cy < 240 && b.id >= 1, "blob centroid on the lattice");
  const ds = Number(fm.downsample), x0 = Number(fm.crop_x0), y0 = Number(fm.crop_y0);
  const an = await until(() => {
    const a = last("/physarum/annotations");
    return a.texts.some((t) => t.text === String(b.id)) ? a : null;
  }, 5000, "annotations naming blob " + b.id);
  check(an.circles.some((c) => Math.abs(c.position.x - (b.cx - x0 + 0.5) / ds) < 30 &&
                               Math.abs(c.position.y - (b.cy - y0 + 0.5) / ds) < 30),
        "a centroid circle near the blob, in image pixels");
  ok(`blobs: ${blobs.nblobs}, blob ${b.id} at (${b.cx.toFixed(1)}, ${b.cy.toFixed(1)}) annotated`);
  await until(() => last("/physarum/stimuli").items.some((i) => i.id === stim && i.kind === "attract"),
              5000, "the attractant on /physarum/stimuli");
  await until(() => s.msgs[subOf["/physarum/events"]].some((m) => {
    const e = JSON.parse(m.text);
    return e.command === "attract" && e.result === "ok";
  }), 5000, "the attract event");
  const st = last("/physarum/status");
  check(/^[0-9a-f]{16}$/.test(st.instance_id) && typeof st.mode === "string", "status decodes");
  // (the first may be the one cached from before this client came)
  await until(() => last("/physarum/bridge").browsers >= 1, 3000, "the bridge counting this client");
  ok(`stimulus ${stim} on /physarum/stimuli and /physarum/events; status mode ${st.mode}`);

  // The service, valid and invalid.
  const status = await call(s, { cmd: "status" });
  check(status.reply && status.reply.ok === true && Number.isInteger(status.reply.step) &&
        status.reply.instance === st.instance_id, "status through the service");
  const unknown = await call(s, { cmd: "nonsense" });
  check(unknown.reply && unknown.reply.ok === false && unknown.reply.error === "unknown_name",
        "an unknown command: the daemon's refusal, as the reply: " + JSON.stringify(unknown));
  const range = await call(s, { cmd: "set", name: "SA", value: 500 });
  check(range.reply && range.reply.error === "out_of_range" && /SA/.test(range.reply.message),
        "out of range: the daemon's message");
  const bad = await call(s, "{not json");
  check(/not JSON/.test(bad.failure || ""), "bad JSON: a serviceCallFailure: " + JSON.stringify(bad));
  const nocmd = await call(s, { x: 1 });
  check(/string "cmd"/.test(nocmd.failure || ""), "no cmd: a failure");
  const nosvc = await call(s, { cmd: "status" }, { service: 9 });
  check(/no service 9/.test(nosvc.failure || ""), "an unknown service id: a failure");
  const cbor = await call(s, { cmd: "status" }, { encoding: "cbor" });
  check(/encoding must be "json"/.test(cbor.failure || ""), "another encoding: a failure");
  const removed = await call(s, { cmd: "remove", stimulus: stim });
  check(removed.reply && removed.reply.ok, "remove through the service");
  ok("service: valid calls answered, invalid ones refused with the reason");
  s.c.unsubscribe(subOf["/physarum/flux"]);
  await sleep(300);
  const n = s.msgs[subOf["/physarum/flux"]].length;
  await sleep(800);
  check(s.msgs[subOf["/physarum/flux"]].length === n, "no flux after unsubscribe");
  ok("unsubscribe stops the channel");
  s.c.close();
}

async function statusAfter(s, before, re, what) {
  const m = await until(() => s.statuses.slice(before).find((x) => re.test(x.message)), 5000, what);
  check(m.level === 2, what + " is an error status");
  return m;
}

async function hostileMode() {
  const s = await open(url);
  const send = (d) => s.ws.send(d);
  let n = s.statuses.length;
  send("{bad json");
  await statusAfter(s, n, /not JSON/, "bad JSON");
  n = s.statuses.length;
  send('{"op":"frobnicate"}');
  await statusAfter(s, n, /unknown op 'frobnicate'/, "an unknown op");
  n = s.statuses.length;
  send('{"op":"advertise","channels":[]}');
  await statusAfter(s, n, /clientPublish/, "an op this server does not offer");
  n = s.statuses.length;
  send(Buffer.from([0x07, 1, 2, 3]));
  await statusAfter(s, n, /unknown binary opcode 0x07/, "an unknown binary opcode");
  n = s.statuses.length;
  send('{"op":"subscribe","subscriptions":[{"id":1,"channelId":99}]}');
  await statusAfter(s, n, /no channel 99/, "a subscription to no channel");
  n = s.statuses.length;
  send("[" + "1,".repeat(600000) + "1]");
  await statusAfter(s, n, /bytes was refused: at most/, "a huge message");
  ok("bad JSON, unknown op, unoffered op, unknown opcode, no channel, huge message: each told");
  // One JSON value and nothing after it, and no NUL in a string or key: cJSON stops at
  // the value's end, and a C string at a NUL, so either would pass on something else.
  n = s.statuses.length;
  send('{"op":"subscribe","subscriptions":[{"id":1,"channelId":8}]} trailing');
  await statusAfter(s, n, /bytes after its end, from byte 60/, "a text message with bytes after it");
  n = s.statuses.length;
  send('{"op":"subscribe\\u0000x","subscriptions":[{"id":1,"channelId":8}]}');
  await statusAfter(s, n, /\\u0000 at byte 16/, "an op cut short by \\u0000");
  check(!(1 in s.msgs), "neither subscribed");
  const cases = [['{"cmd":"status"} {"cmd":"reset"}', /bytes after its end, from byte 17/],
                 ['{"cmd":"status"}\u0000', /a NUL byte at byte 16/],
                 ['{"cmd":"get","name\\u0000zz":"x"}', /\\u0000 at byte 18/],
                 ['{"cmd":"clear","owner":"alice\\u0000bob"}', /\\u0000 at byte 29/],
                 ['{"cmd":"reset","seed":9007199254740993}', /beyond 2\^53 at byte 22/]];
  for (const [body, want] of cases) {
    const r = await call(s, body);
    check(r.failure && want.test(r.failure), body + ": refused naming why: " + JSON.stringify(r));
  }
  const esc = await call(s, '{"cmd":"status","id":"a\\\\u0000"}'); // an escaped backslash
  check(esc.reply && esc.reply.ok && esc.reply.id === "a\\u0000", "\\\\u0000 is no NUL: " +
        JSON.stringify(esc));
  ok("trailing bytes, a raw NUL, \\u0000 in a key or a string, a number JSON would round: " +
     "refused, naming the byte; " +
     "the request's own id comes back as it was");
  n = s.statuses.length;
  for (let i = 0; i < 2000; i++) send('{"op":"unsubscribe","subscriptionIds":[]}');
  await statusAfter(s, n, /too many messages/, "a flood");
  ok("a flood of 2000 messages: told, the rest ignored");
  await sleep(4500); // the budget refills
  const st = await call(s, { cmd: "status" });
  check(st.reply && st.reply.ok, "the same connection is served after its flood");
  const other = await open(url);
  const st2 = await call(other, { cmd: "status" });
  check(st2.reply && st2.reply.ok && !s.closed, "another client is served; the first still open");
  ok("after all that, this connection and a new one are served");
  s.c.close();
  other.c.close();
}

function refused(u, opts, want) {
  return new Promise((resolve) => {
    const ws = new WebSocket(u, opts.protocols ?? [FoxgloveClient.SUPPORTED_SUBPROTOCOL], opts);
    ws.on("unexpected-response", (_req, res) => { resolve(res.statusCode); ws.terminate(); });
    ws.on("open", () => { resolve("open"); ws.close(); });
    ws.on("error", (e) => resolve("error " + e.message));
  });
}

async function admissionMode() {
  const u = new URL(url), token = u.searchParams.get("token"), port = u.port;
  const base = `ws://127.0.0.1:${port}/`;
  const cases = [
    ["no token", base, {}, 403],
    ["a wrong token", base + "?token=" + "0".repeat(32), {}, 403],
    ["a token one character short", base + "?token=" + token.slice(0, -1), {}, 403],
    ["a foreign Origin", url, { origin: "http://evil.example" }, 403],
    ["an Origin of another port", url, { origin: "http://127.0.0.1:1" }, 403],
    ["a rebound name (Host and Origin evil.example)", url,
     { origin: `http://evil.example:${port}`, headers: { Host: `evil.example:${port}` } }, 403],
    ["no subprotocol", url, { protocols: [] }, 400],
    ["the page's own Origin", url, { origin: `http://127.0.0.1:${port}` }, "open"],
    ["localhost's Origin", `ws://localhost:${port}/?token=${token}`,
     { origin: `http://localhost:${port}` }, "open"],
    ["no Origin (not a browser)", url, {}, "open"],
  ];
  for (const [what, u2, opts, want] of cases) {
    const got = await refused(u2, opts, want);
    check(got === want, `${what}: wanted ${want}, got ${got}`);
    ok(`${what}: ${got}`);
  }
}

async function readonlyMode() {
  const s = await open(url);
  check(s.info.metadata.read_only === "true", "serverInfo says read-only");
  const st = await call(s, { cmd: "status" });
  check(st.reply && st.reply.ok, "a read-only bridge answers status");
  for (const cmd of [{ cmd: "attract", x: 50, y: 50 }, { cmd: "pause" },
                     { cmd: "set", name: "pID", value: 0.1 }]) {
    const r = await call(s, cmd);
    check(/read-only/.test(r.failure || ""), cmd.cmd + " refused as read-only: " + JSON.stringify(r));
  }
  const list = await call(s, { cmd: "list" });
  check(list.reply && list.reply.ok && list.reply.stimuli.length === 0, "nothing was placed");
  ok("read-only: queries answered, attract/pause/set refused, nothing changed");
  s.c.close();
}

async function fullMode() {
  const n = Number(rest[0]);
  const held = [];
  for (let i = 0; i < n; i++) held.push(await open(url));
  const got = await refused(url, {}, 503);
  check(got === 503, `client ${n + 1} of --max-clients ${n}: wanted 503, got ${got}`);
  held.pop().c.close();
  await sleep(300);
  const again = await refused(url, {}, "open");
  check(again === "open", "admitted again once one left");
  ok(`--max-clients ${n}: the next refused (503), admitted when one left`);
  held.forEach((s) => s.c.close());
}

async function loadMode() {
  const n = Number(rest[0]), seconds = Number(rest[1]);
  const clients = [];
  for (let i = 0; i < n; i++) {
    const s = await open(url);
    for (const ch of s.channels) s.c.subscribe(ch.id);
    clients.push(s);
  }
  // Client 0 never reads again: the kernel's buffers fill, then the bridge's queue for it.
  clients[0].ws._socket.pause();
  console.log("ready");
  const counts = () => clients.map((s) => (s.msgs[0] || []).length);
  await sleep(1000);
  const c0 = counts();
  console.log("start"); // web_test.py counts the frames published from here ...
  await sleep(seconds * 1000);
  const c1 = counts();
  console.log("end"); // ... to here
  // what the bridge says of itself, as a reader sees it (channel 8: subscription 7)
  const bridge = JSON.parse(clients[1].msgs[7].at(-1).text);
  console.log(JSON.stringify({ flux: c1.map((v, i) => v - c0[i]), seconds, bridge }));
  process.exit(0);
}

async function pingMode() {
  const s = await open(url);
  const st = await call(s, { cmd: "status" });
  check(st.reply && st.reply.ok === true, "status answered: " + JSON.stringify(st));
  ok(`status through ${url.replace(/token=\w+/, "token=...")}: step ${st.reply.step}`);
  s.c.close();
}

const modes = { ping: pingMode, client: clientMode, hostile: hostileMode, admission: admissionMode,
                readonly: readonlyMode, full: fullMode, load: loadMode };
if (!modes[mode]) die("mode: " + Object.keys(modes).join(", "));
modes[mode]().then(() => process.exit(0), (e) => die(e.stack || String(e)));
