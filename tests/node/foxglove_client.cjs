// Foxglove's own client library (@foxglove/ws-protocol, as the Foxglove app uses it)
// against the auvrig bridge, and Foxglove's MCAP reader (@mcap/core) on run logs.
// Well-known messages are checked against the official JSON schemas (@foxglove/schemas).
//
//   node foxglove_client.cjs live URL PLAN_JSON   -> one JSON report on stdout
//   node foxglove_client.cjs logs FILE.mcap ...   -> one JSON report on stdout
//   node foxglove_client.cjs watch URL SIGNAL MS    (a /signals channel with SIGNAL)
//   node foxglove_client.cjs sets URL NAME N LO HI  (N timed parameter sets)
//   node foxglove_client.cjs hold URL SECONDS       (subscribed to everything)
//   node foxglove_client.cjs handshake URL ORIGIN   (ORIGIN "-": none; opened or status)
//   node foxglove_client.cjs storm URL NAME N LO HI (N sets at once, then gone)
//   node foxglove_client.cjs setmany URL SETS_JSON  (each set [[name, value], ...] whole,
//                                                    its reply and status messages)
//
// ORIGIN in the environment sets the handshake's Origin header, as a browser would;
// PROTOCOLS (comma separated) the subprotocols offered (default: foxglove.sdk.v1 and
// the library's own, foxglove.websocket.v1).
//
// In live mode the script prints "WATCHING" on stdout once it is subscribed (what
// happens on the target from then on, for PLAN.watch_ms, is in its report), and
// "EXTERNAL <name>" when it waits for a parameter change made elsewhere, and goes
// on when it sees it in the panel's feed.
"use strict";

const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const Ajv = require("ajv");
const schemas = require("@foxglove/schemas/jsonschema");
const fs = require("fs");

const ajv = new Ajv({ strict: false, allErrors: false });
const validators = {
  "foxglove.FrameTransform": ajv.compile(schemas.FrameTransform),
  "foxglove.SceneUpdate": ajv.compile(schemas.SceneUpdate),
  "foxglove.Log": ajv.compile(schemas.Log),
};
const decoder = new TextDecoder();

function validate(schemaName, msg, report) {
  const v = validators[schemaName];
  if (!v) return;
  report.validated[schemaName] = (report.validated[schemaName] || 0) + 1;
  if (!v(msg)) {
    report.invalid.push({ schema: schemaName, errors: ajv.errorsText(v.errors) });
  }
}

function offered() {
  return process.env.PROTOCOLS ? process.env.PROTOCOLS.split(",")
    : ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL];
}

function connect(url) {
  const opts = process.env.ORIGIN ? { origin: process.env.ORIGIN } : {};
  const ws = new WebSocket(url, offered(), opts);
  const client = new FoxgloveClient({ ws });
  const state = { ws, client, channels: new Map(), subs: new Map(), messages: {},
                  statuses: [], params: [], protocol: null };
  client.on("advertise", (chans) => { for (const c of chans) state.channels.set(c.id, c); });
  client.on("unadvertise", (ids) => { for (const id of ids) state.channels.delete(id); });
  client.on("status", (s) => state.statuses.push(s));
  state.waiters = new Map();
  ws.on("close", (code) => { state.closed = { code }; });
  client.on("parameterValues", (p) => {
    state.params.push(p);
    const w = p.id && state.waiters.get(p.id);
    if (w) { state.waiters.delete(p.id); w(p); }
  });
  client.on("message", ({ subscriptionId, data }) => {
    const ch = state.subs.get(subscriptionId);
    if (!ch) return;
    const msg = JSON.parse(decoder.decode(data));
    (state.messages[ch.topic] = state.messages[ch.topic] || []).push({ schema: ch.schemaName, msg });
  });
  state.opened = new Promise((resolve, reject) => {
    client.on("serverInfo", (info) => { state.info = info; state.protocol = ws.protocol; resolve(); });
    client.on("error", reject);
  });
  return state;
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function until(fn, ms, what) {
  const end = Date.now() + ms;
  while (Date.now() < end) {
    const v = fn();
    if (v) return v;
    await sleep(20);
  }
  throw new Error(`timed out waiting for ${what}`);
}

function subscribeAll(state, topics) {
  for (const c of state.channels.values()) {
    if (topics.includes(c.topic)) {
      const id = state.client.subscribe(c.id);
      state.subs.set(id, c);
    }
  }
}

function summary(state, report, key) {
  const counts = {};
  for (const [topic, list] of Object.entries(state.messages)) {
    counts[topic] = list.length;
    for (const { schema, msg } of list) validate(schema, msg, report);
  }
  report[key] = counts;
}

async function live(url, plan) {
  const report = { validated: {}, invalid: [] };
  const topics = ["/signals", "/tf", "/scene", "/log", "/scopes"];
  // Two clients at once, as a team watching the same vehicle would be.
  const a = connect(url), b = connect(url);
  await Promise.all([a.opened, b.opened]);
  report.protocol = a.protocol;
  report.capabilities = a.info.capabilities;
  await until(() => [...a.channels.values()].some((c) => c.topic === "/signals"), 5000, "/signals");
  report.channels = [...a.channels.values()].map((c) => ({ topic: c.topic, encoding: c.encoding,
                                                            schemaName: c.schemaName }));
  subscribeAll(a, topics);
  subscribeAll(b, ["/signals"]);
  process.stdout.write("WATCHING\n");
  const t0 = Date.now();
  await sleep(plan.watch_ms);
  report.watch_s = (Date.now() - t0) / 1000;
  summary(a, report, "received");
  report.second_client_signals = (b.messages["/signals"] || []).length;
  report.first_signals = (a.messages["/signals"] || []).slice(-1).map((m) => m.msg)[0] || null;
  report.first_tf = (a.messages["/tf"] || []).slice(-1).map((m) => m.msg)[0] || null;
  report.scopes = (a.messages["/scopes"] || []).map((m) => ({
    scope: m.msg.scope, seq: m.msg.seq, samples: m.msg.ticks.length,
    trigger_tick: m.msg.trigger_tick }));
  b.client.close();

  // Parameters: all of them, then a set, then a set out of bounds.
  a.client.getParameters([], "all");
  const all = await until(() => a.params.find((p) => p.id === "all"), 5000, "parameters");
  report.parameters = Object.fromEntries(all.parameters.map((p) => [p.name, p.value]));
  a.client.subscribeParameterUpdates(Object.keys(report.parameters));
  a.client.setParameters([{ name: plan.set.name, value: plan.set.value }], "set");
  const set = await until(() => a.params.find((p) => p.id === "set"), 8000, "set reply");
  report.set_reply = set.parameters;
  const nStatus = a.statuses.length;
  a.client.setParameters([{ name: plan.bad.name, value: plan.bad.value }], "bad");
  const bad = await until(() => a.params.find((p) => p.id === "bad"), 8000, "bad reply");
  report.bad_reply = bad.parameters;
  await until(() => a.statuses.length > nStatus, 3000, "a status for the refusal");
  report.bad_status = a.statuses.slice(nStatus);

  // A change made elsewhere reaches the panel.
  const seen = a.params.length;
  process.stdout.write(`EXTERNAL ${plan.external.name}\n`);
  const ext = await until(() => a.params.slice(seen).find((p) => p.parameters.some(
    (q) => q.name === plan.external.name && Math.abs(q.value - plan.external.value) < 1e-9)),
    8000, "the external change");
  report.external_seen = ext.parameters;
  report.logs = (a.messages["/log"] || []).map((m) => m.msg.message);
  for (const { schema, msg } of a.messages["/log"] || []) validate(schema, msg, report);

  // Disconnect, reconnect: the target ran on meanwhile.
  const lastTick = report.first_signals ? report.first_signals.tick : -1;
  a.client.close();
  await sleep(300);
  const c = connect(url);
  await c.opened;
  await until(() => [...c.channels.values()].some((ch) => ch.topic === "/signals"), 5000,
              "/signals after reconnecting");
  subscribeAll(c, ["/signals", "/tf"]);
  await until(() => (c.messages["/signals"] || []).length >= 5, 5000, "signals after reconnecting");
  const after = c.messages["/signals"].slice(-1)[0].msg;
  report.reconnected_tick_advance = after.tick - lastTick;
  summary(c, report, "received_after_reconnect");
  c.client.close();
  return report;
}

async function watch(url, signal, ms) {
  // Connect, wait for a /signals channel that carries SIGNAL, take a few samples.
  const end = Date.now() + ms;
  const report = { validated: {}, invalid: [] };
  while (Date.now() < end) {
    const s = connect(url);
    try {
      await s.opened;
      const ch = await until(() => [...s.channels.values()].find((c) => c.topic === "/signals"
        && JSON.parse(c.schema).properties[signal]), Math.max(100, end - Date.now()),
        `/signals with ${signal}`);
      subscribeAll(s, ["/signals", "/tf"]);
      await until(() => (s.messages["/signals"] || []).length >= 3, Math.max(100, end - Date.now()),
                  "samples");
      report.samples = s.messages["/signals"].map((m) => m.msg);
      report.schema_signals = Object.keys(JSON.parse(ch.schema).properties);
      summary(s, report, "received");
      s.client.close();
      return report;
    } catch (err) {
      report.last_error = String(err);
      s.client.close();
      await sleep(200);
    }
  }
  throw new Error(`no ${signal} on /signals within ${ms} ms: ${report.last_error}`);
}

async function sets(url, name, n, lo, hi) {
  // N parameter sets, one after the other, each timed from send to its reply (which the
  // bridge sends once the target has applied the set at a tick).
  const s = connect(url);
  await s.opened;
  const ms = [];
  for (let i = 0; i < n; i++) {
    const id = `s${i}`;
    const reply = new Promise((resolve) => s.waiters.set(id, resolve));
    const t0 = performance.now();
    s.client.setParameters([{ name, value: i % 2 ? hi : lo }], id);
    await Promise.race([reply, sleep(10000)]);
    if (s.waiters.has(id)) throw new Error(`no reply to set ${id} within 10 s`);
    ms.push(performance.now() - t0);
    s.params.length = 0;
  }
  s.client.close();
  ms.sort((a, b) => a - b);
  const q = (f) => ms[Math.min(ms.length - 1, Math.floor(f * ms.length))];
  return { n, p50_ms: q(0.5), p99_ms: q(0.99), max_ms: ms[ms.length - 1] };
}

async function setmany(url, sets) {
  // Each set sent whole (one setParameters of all its names), its reply waited for: what
  // the bridge answered, and the status messages (refusals) it sent meanwhile.
  const s = connect(url);
  await s.opened;
  const out = [];
  for (let i = 0; i < sets.length; i++) {
    const id = `m${i}`;
    const reply = new Promise((resolve) => s.waiters.set(id, resolve));
    const before = s.statuses.length;
    s.client.setParameters(sets[i].map(([name, value]) => ({ name, value })), id);
    await Promise.race([reply, sleep(10000)]);
    const answered = !s.waiters.has(id);
    s.waiters.delete(id);
    const got = s.params.find((p) => p.id === id);
    out.push({ answered, reply: got ? got.parameters : [],
               statuses: s.statuses.slice(before).map((x) => x.message) });
  }
  s.client.close();
  return { sets: out };
}

async function hold(url, seconds) {
  // A Foxglove client subscribed to everything for SECONDS: what it received.
  const s = connect(url);
  await s.opened;
  await until(() => [...s.channels.values()].some((c) => c.topic === "/signals"), 5000, "/signals");
  subscribeAll(s, [...s.channels.values()].map((c) => c.topic));
  await sleep(seconds * 1000);
  const counts = Object.fromEntries(Object.entries(s.messages).map(([k, v]) => [k, v.length]));
  // closed: the server ended the connection (it does so to a client it cannot keep up with)
  const report = { seconds, counts, closed: s.closed || null,
                   statuses: s.statuses.map((x) => x.message) };
  s.client.close();
  return report;
}

function handshake(url, origin) {
  // One handshake as a browser page of ORIGIN makes it: opened, or the HTTP status.
  return new Promise((resolve) => {
    const opts = origin === "-" ? {} : { origin };
    const ws = new WebSocket(url, offered(), opts);
    ws.on("open", () => { const protocol = ws.protocol; ws.close(); resolve({ opened: true, protocol }); });
    ws.on("unexpected-response", (req, res) => {
      let body = "";
      res.on("data", (d) => { body += d; });
      res.on("end", () => resolve({ opened: false, status: res.statusCode, body }));
    });
    ws.on("error", (err) => resolve({ opened: false, error: String(err) }));
  });
}

async function storm(url, name, n, lo, hi) {
  // N sets sent at once without waiting for any reply, then the client is gone.
  const s = connect(url);
  await s.opened;
  const t0 = performance.now();
  for (let i = 0; i < n; i++) s.client.setParameters([{ name, value: i % 2 ? hi : lo }], `x${i}`);
  await sleep(50);
  s.client.close();
  return { n, sent_ms: performance.now() - t0, replies: s.params.length };
}

async function logs(files) {
  const { McapIndexedReader } = require("@mcap/core");
  const { decompress } = require("fzstd");
  const report = { files: [], validated: {}, invalid: [] };
  for (const file of files) {
    const fd = await fs.promises.open(file, "r");
    const readable = {
      size: async () => BigInt((await fd.stat()).size),
      read: async (offset, length) => {
        const buf = Buffer.alloc(Number(length));
        await fd.read(buf, 0, Number(length), Number(offset));
        return new Uint8Array(buf.buffer, buf.byteOffset, buf.byteLength);
      },
    };
    const reader = await McapIndexedReader.Initialize({
      readable,
      decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
    });
    const entry = { file, topics: {}, unresolved: 0, first_log_time_ns: null, messages: 0 };
    for await (const m of reader.readMessages()) {
      const ch = reader.channelsById.get(m.channelId);
      const schema = ch && reader.schemasById.get(ch.schemaId);
      if (!ch || !schema) { entry.unresolved += 1; continue; }
      entry.messages += 1;
      if (entry.first_log_time_ns === null) entry.first_log_time_ns = m.logTime.toString();
      entry.topics[ch.topic] = (entry.topics[ch.topic] || 0) + 1;
      const msg = JSON.parse(decoder.decode(m.data));
      validate(schema.name, msg, report);
    }
    entry.metadata = {};
    for await (const meta of reader.readMetadata()) entry.metadata[meta.name] = Object.fromEntries(meta.metadata);
    report.files.push(entry);
    await fd.close();
  }
  return report;
}

(async () => {
  const [mode, ...args] = process.argv.slice(2);
  const report = mode === "live" ? await live(args[0], JSON.parse(args[1]))
    : mode === "watch" ? await watch(args[0], args[1], Number(args[2] || 10000))
      : mode === "sets" ? await sets(args[0], args[1], Number(args[2]), Number(args[3]),
                                     Number(args[4]))
        : mode === "hold" ? await hold(args[0], Number(args[1]))
        : mode === "setmany" ? await setmany(args[0], JSON.parse(args[1]))
          : mode === "handshake" ? await handshake(args[0], args[1])
            : mode === "storm" ? await storm(args[0], args[1], Number(args[2]), Number(args[3]),
                                             Number(args[4]))
              : await logs(args);
  process.stdout.write(JSON.stringify(report) + "\n");
  process.exit(0);
})().catch((err) => {
  process.stdout.write(JSON.stringify({ error: String(err && err.stack || err) }) + "\n");
  process.exit(1);
});
