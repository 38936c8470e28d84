#!/usr/bin/env node
// Foxglove WebSocket protocol test client.
//
//   node client.mjs --url ws://127.0.0.1:8765 --topics /truth,/status [--stall] [--timeout-s 60] [--out FILE]
//
// Connects (retrying every 100 ms until the timeout, since the server may not be up yet),
// subscribes to the channels whose topic is in --topics (with --stall: to every advertised
// channel), decodes every message with its advertised schema (protobuf FileDescriptorSet or JSON
// schema), and keeps per-topic counts and sequence checks. When the server closes the connection
// (or the timeout passes, or SIGTERM/SIGINT arrives) it prints ONE JSON summary object on stdout
// (and to --out) and exits 0; the caller asserts on the summary.
//
// --stall: after subscribing, stop reading from the socket altogether (the TCP socket is paused,
// so the kernel buffers and then the server's per-client queue fill), and wait until the timeout
// or a signal. This is a viewer that never reads, to show that it cannot slow the server down.
//
// Integers that do not fit a double exactly (message and time timestamps, in ns) are written as
// exact JSON integer literals, not as strings.
//
// Exit codes: 0 whenever a summary was printed (connected or not, closed or timed out);
// 2 for a command-line error.

import { writeFileSync } from "node:fs";
import process from "node:process";

import wsProtocol from "@foxglove/ws-protocol";
import protobuf from "protobufjs";
import "protobufjs/ext/descriptor/index.js"; // adds protobuf.Root.fromDescriptor
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

// The Foxglove SDK server (foxglove crate / foxglove-sdk, 0.30) only accepts "foxglove.sdk.v1"
// and "foxglove.sdk.v1.1"; older ws-protocol servers only "foxglove.websocket.v1"
// (FoxgloveClient.SUPPORTED_SUBPROTOCOL). "foxglove.sdk.v1" has the same messages as
// "foxglove.websocket.v1" (inline schemas in `advertise`), which is what FoxgloveClient parses.
// "foxglove.sdk.v1.1" (schema tables) is deliberately not offered: FoxgloveClient cannot parse it.
const SUBPROTOCOLS = ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL];
const RETRY_MS = 100;
const STALL_SETTLE_MS = 250; // wait this long after the last advertise before pausing the socket
const MAX_ERRORS = 50;
const MAX_STATUS = 1000;

// ---------------------------------------------------------------------------------------------
// Command line

function usage(msg) {
  process.stderr.write(
    `client.mjs: ${msg}\n` +
      "usage: node client.mjs --url ws://HOST:PORT --topics /a,/b [--stall] [--timeout-s 60] [--out FILE]\n",
  );
  process.exit(2);
}

function parseArgs(argv) {
  const opts = { url: null, topics: [], stall: false, timeoutS: 60, out: null };
  for (let i = 0; i < argv.length; i++) {
    const arg = argv[i];
    const [name, inlineValue] = arg.includes("=") ? arg.split(/=(.*)/s, 2) : [arg, undefined];
    const value = () => {
      if (inlineValue !== undefined) return inlineValue;
      if (i + 1 >= argv.length) usage(`${name} needs a value`);
      return argv[++i];
    };
    switch (name) {
      case "--url":
        opts.url = value();
        break;
      case "--topics":
        opts.topics = value()
          .split(",")
          .map((t) => t.trim())
          .filter((t) => t.length > 0);
        break;
      case "--stall":
        if (inlineValue !== undefined) usage("--stall takes no value");
        opts.stall = true;
        break;
      case "--timeout-s": {
        const v = value();
        const n = Number(v);
        if (!Number.isFinite(n) || n <= 0) usage(`--timeout-s must be a positive number, got '${v}'`);
        opts.timeoutS = n;
        break;
      }
      case "--out":
        opts.out = value();
        break;
      case "-h":
      case "--help":
        process.stdout.write(
          "usage: node client.mjs --url ws://HOST:PORT --topics /a,/b [--stall] [--timeout-s 60] [--out FILE]\n",
        );
        process.exit(0);
        break;
      default:
        usage(`unknown argument '${arg}'`);
    }
  }
  if (!opts.url) usage("--url is required");
  let parsed;
  try {
    parsed = new URL(opts.url);
  } catch {
    usage(`--url is not a URL: '${opts.url}'`);
  }
  if (parsed.protocol !== "ws:" && parsed.protocol !== "wss:") {
    usage(`--url must be ws:// or wss://, got '${opts.url}'`);
  }
  if (!opts.stall && opts.topics.length === 0) usage("--topics is required (unless --stall)");
  return opts;
}

const opts = parseArgs(process.argv.slice(2));

// ---------------------------------------------------------------------------------------------
// JSON output with exact big integers

const BIG_TAG = "\u0000bigint:";

/** Number if it is exactly representable, else the bigint itself (written as an exact literal). */
function safeInt(big) {
  if (typeof big !== "bigint") return big;
  return big >= BigInt(Number.MIN_SAFE_INTEGER) && big <= BigInt(Number.MAX_SAFE_INTEGER)
    ? Number(big)
    : big;
}

function toJson(value) {
  const text = JSON.stringify(value, (_key, v) => {
    if (typeof v === "bigint") return BIG_TAG + v.toString();
    if (v instanceof Uint8Array) return Buffer.from(v.buffer, v.byteOffset, v.byteLength).toString("base64");
    return v;
  });
  // The tag starts with U+0000, which JSON.stringify writes as the six characters \u0000; a
  // decoded string would have to start with NUL + "bigint:" + digits to be mistaken for it.
  return text.replace(/"\\u0000bigint:(-?\d+)"/g, "$1");
}

/** Deep copy of a decoded message safe for JSON (bigints kept exact, bytes as base64). */
function jsonSafe(value) {
  return JSON.parse(
    JSON.stringify(value, (_k, v) => {
      if (typeof v === "bigint") return { __bigint: v.toString() };
      if (v instanceof Uint8Array) return Buffer.from(v.buffer, v.byteOffset, v.byteLength).toString("base64");
      return v;
    }),
    (_k, v) => (v && typeof v === "object" && typeof v.__bigint === "string" ? safeInt(BigInt(v.__bigint)) : v),
  );
}

// ---------------------------------------------------------------------------------------------
// State

const startedAt = Date.now();
const deadline = startedAt + opts.timeoutS * 1000;
const wanted = new Set(opts.topics);

const state = {
  connected: false,
  closed: false,
  timedOut: false,
  signal: null,
  subprotocol: null,
  connectAttempts: 0,
  lastConnectError: null,
  closeCode: null,
  closeReason: null,
  serverInfo: null,
  statusMessages: [],
  statusCount: 0,
  timeCount: 0,
  firstTimeNs: null,
  lastTimeNs: null,
  unadvertised: 0,
  errors: [],
  errorCount: 0,
  stalled: false,
  stalledAtMs: null,
  unknownSubscription: 0,
};

/** channel id -> { id, topic, encoding, schemaName, schemaEncoding, schema, subscribed, decoder } */
const channels = new Map();
/** subscription id -> channel id */
const subscriptions = new Map();
/** topic -> stats */
const topicStats = new Map();

function statsFor(topic) {
  let s = topicStats.get(topic);
  if (!s) {
    s = {
      advertised: false,
      subscribed: false,
      channel_id: null,
      encoding: null,
      schema_name: null,
      schema_encoding: null,
      schema_len: null,
      schema_error: null,
      seq_field: topic === "/status" ? "tick" : "seq",
      count: 0,
      bytes: 0,
      first_seq: null,
      last_seq: null,
      gaps: 0,
      non_increasing: 0,
      missing_seq: 0,
      decode_failures: 0,
      first_decode_error: null,
      required_violations: 0,
      missing_required: [],
      first_timestamp_ns: null,
      last_timestamp_ns: null,
      first_message: null,
    };
    topicStats.set(topic, s);
  }
  return s;
}
for (const t of opts.topics) statsFor(t);

function recordError(msg) {
  state.errorCount++;
  if (state.errors.length < MAX_ERRORS) {
    state.errors.push(msg);
    process.stderr.write(`client.mjs: ${msg}\n`);
  }
}

function errMsg(err) {
  if (err == null) return "unknown error";
  if (typeof err === "string") return err;
  return err.message || err.code || String(err);
}

// ---------------------------------------------------------------------------------------------
// Decoding

const textDecoder = new TextDecoder("utf-8", { fatal: true });

function makeDecoder(ch) {
  if (ch.encoding === "protobuf") {
    if (ch.schemaEncoding !== undefined && ch.schemaEncoding !== "protobuf") {
      throw new Error(`protobuf channel with schemaEncoding '${ch.schemaEncoding}'`);
    }
    const descriptorBytes = Buffer.from(ch.schema, "base64");
    const root = protobuf.Root.fromDescriptor(descriptorBytes);
    const type = root.lookupType(ch.schemaName);
    return (bytes) => {
      const msg = type.decode(bytes);
      return type.toObject(msg, { longs: Number, enums: String, bytes: String, defaults: true, arrays: true });
    };
  }
  if (ch.encoding === "json") {
    let required = [];
    if (ch.schemaEncoding === "jsonschema" && ch.schema) {
      const schema = JSON.parse(ch.schema);
      if (Array.isArray(schema.required)) required = schema.required.map(String);
    } else if (ch.schemaEncoding !== undefined && ch.schemaEncoding !== "" && ch.schemaEncoding !== "jsonschema") {
      throw new Error(`json channel with schemaEncoding '${ch.schemaEncoding}'`);
    }
    return (bytes, stats) => {
      const obj = JSON.parse(textDecoder.decode(bytes));
      if (required.length > 0) {
        const isObj = obj !== null && typeof obj === "object" && !Array.isArray(obj);
        const missing = isObj ? required.filter((k) => !Object.prototype.hasOwnProperty.call(obj, k)) : required;
        if (missing.length > 0) {
          stats.required_violations++;
          for (const k of missing) if (!stats.missing_required.includes(k)) stats.missing_required.push(k);
        }
      }
      return obj;
    };
  }
  throw new Error(`unsupported message encoding '${ch.encoding}'`);
}

function seqValue(v) {
  if (typeof v === "number" && Number.isFinite(v)) return v;
  if (typeof v === "bigint") return Number(v);
  if (typeof v === "string" && /^-?\d+$/.test(v)) return Number(v);
  // protobufjs Long, if longs were not converted
  if (v && typeof v === "object" && typeof v.toNumber === "function") return v.toNumber();
  return null;
}

function onMessage(event) {
  const channelId = subscriptions.get(event.subscriptionId);
  const ch = channelId === undefined ? undefined : channels.get(channelId);
  if (!ch) {
    state.unknownSubscription++;
    return;
  }
  const s = statsFor(ch.topic);
  s.count++;
  const view = event.data;
  const bytes = new Uint8Array(view.buffer, view.byteOffset, view.byteLength);
  s.bytes += bytes.byteLength;
  const ts = safeInt(event.timestamp);
  if (s.first_timestamp_ns === null) s.first_timestamp_ns = ts;
  s.last_timestamp_ns = ts;

  if (!ch.decoder) {
    s.decode_failures++;
    if (s.first_decode_error === null) s.first_decode_error = `no decoder: ${s.schema_error ?? "unknown"}`;
    return;
  }
  let decoded;
  try {
    decoded = ch.decoder(bytes, s);
  } catch (err) {
    s.decode_failures++;
    if (s.first_decode_error === null) s.first_decode_error = errMsg(err);
    return;
  }
  if (s.first_message === null) s.first_message = jsonSafe(decoded);

  const raw = decoded !== null && typeof decoded === "object" ? decoded[s.seq_field] : undefined;
  const seq = seqValue(raw);
  if (seq === null) {
    s.missing_seq++;
    return;
  }
  if (s.first_seq === null) {
    s.first_seq = seq;
  } else if (seq > s.last_seq) {
    s.gaps += seq - s.last_seq - 1;
  } else {
    s.non_increasing++;
  }
  s.last_seq = seq;
}

// ---------------------------------------------------------------------------------------------
// Summary and exit

let finished = false;

function summary() {
  const chList = [...channels.values()].map((c) => ({
    id: c.id,
    topic: c.topic,
    encoding: c.encoding,
    schema_name: c.schemaName,
    schema_encoding: c.schemaEncoding ?? null,
    subscribed: c.subscribed,
  }));
  const topics = {};
  for (const [t, s] of topicStats) topics[t] = s;
  return {
    url: opts.url,
    stall: opts.stall,
    requested_topics: opts.topics,
    connected: state.connected,
    closed: state.closed,
    timed_out: state.timedOut,
    signal: state.signal,
    subprotocol: state.subprotocol,
    connect_attempts: state.connectAttempts,
    last_connect_error: state.lastConnectError,
    close_code: state.closeCode,
    close_reason: state.closeReason,
    elapsed_s: (Date.now() - startedAt) / 1000,
    server_info: state.serverInfo,
    status_count: state.statusCount,
    status_messages: state.statusMessages,
    time: { count: state.timeCount, first_ns: state.firstTimeNs, last_ns: state.lastTimeNs },
    channels: chList,
    missing_topics: opts.topics.filter((t) => !topicStats.get(t)?.advertised),
    unadvertised: state.unadvertised,
    unknown_subscription_messages: state.unknownSubscription,
    stalled: state.stalled,
    stalled_at_s: state.stalledAtMs === null ? null : state.stalledAtMs / 1000,
    error_count: state.errorCount,
    errors: state.errors,
    topics,
  };
}

function finish() {
  if (finished) return;
  finished = true;
  let text;
  try {
    text = toJson(summary());
  } catch (err) {
    process.stderr.write(`client.mjs: cannot serialise summary: ${errMsg(err)}\n`);
    text = JSON.stringify({ connected: state.connected, closed: state.closed, summary_error: errMsg(err) });
  }
  if (opts.out) {
    try {
      writeFileSync(opts.out, text + "\n");
    } catch (err) {
      process.stderr.write(`client.mjs: cannot write --out ${opts.out}: ${errMsg(err)}\n`);
    }
  }
  process.stdout.write(text + "\n", () => process.exit(0));
}

for (const sig of ["SIGTERM", "SIGINT"]) {
  process.on(sig, () => {
    state.signal = sig;
    finish();
  });
}
process.on("uncaughtException", (err) => {
  recordError(`internal error: ${errMsg(err)}`);
  finish();
});

const deadlineTimer = setTimeout(
  () => {
    state.timedOut = true;
    if (!state.connected && state.lastConnectError) {
      process.stderr.write(`client.mjs: could not connect to ${opts.url}: ${state.lastConnectError}\n`);
    }
    finish();
  },
  Math.max(0, deadline - Date.now()),
);

// ---------------------------------------------------------------------------------------------
// Connection

let stallTimer = null;

function scheduleStall(ws) {
  if (!opts.stall || state.stalled) return;
  if (stallTimer) clearTimeout(stallTimer);
  stallTimer = setTimeout(() => {
    state.stalled = true;
    state.stalledAtMs = Date.now() - startedAt;
    // ws.pause() pauses the net.Socket and keeps ws from resuming it on its own.
    if (typeof ws.pause === "function") ws.pause();
    else ws._socket?.pause();
    process.stderr.write(
      `client.mjs: stalled: subscribed to ${subscriptions.size} channel(s), no longer reading\n`,
    );
  }, STALL_SETTLE_MS);
}

function connect() {
  if (finished) return;
  state.connectAttempts++;
  let ws;
  try {
    ws = new WebSocket(opts.url, SUBPROTOCOLS, { handshakeTimeout: 2000, perMessageDeflate: false });
  } catch (err) {
    process.stderr.write(`client.mjs: cannot open ${opts.url}: ${errMsg(err)}\n`);
    finish();
    return;
  }
  let opened = false;
  let fatal = false;
  // An HTTP answer other than 101 means a server is there but refuses us (e.g. a subprotocol
  // mismatch gives 400): retrying will not help.
  ws.on("unexpected-response", (_req, res) => {
    fatal = true;
    state.lastConnectError = `server answered HTTP ${res.statusCode} ${res.statusMessage ?? ""}`.trim();
    res.resume();
    ws.terminate();
  });

  const client = new FoxgloveClient({ ws });

  client.on("open", () => {
    opened = true;
    state.connected = true;
    state.subprotocol = ws.protocol || null;
  });

  client.on("error", (err) => {
    if (!opened) {
      if (!fatal) state.lastConnectError = errMsg(err);
      return; // "close" follows and retries (or, if fatal, gives up)
    }
    recordError(`protocol error: ${errMsg(err)}`);
  });

  client.on("close", (event) => {
    if (!opened) {
      if (fatal || finished) {
        if (fatal) {
          process.stderr.write(`client.mjs: could not connect to ${opts.url}: ${state.lastConnectError}\n`);
          finish();
        }
        return;
      }
      if (Date.now() + RETRY_MS < deadline) setTimeout(connect, RETRY_MS);
      return;
    }
    state.closed = true;
    state.closeCode = event?.code ?? null;
    state.closeReason = event?.reason || null;
    clearTimeout(deadlineTimer);
    finish();
  });

  const guard =
    (name, fn) =>
    (...args) => {
      try {
        fn(...args);
      } catch (err) {
        recordError(`${name} handler: ${errMsg(err)}`);
      }
    };

  client.on(
    "serverInfo",
    guard("serverInfo", (info) => {
      state.serverInfo = {
        name: info.name,
        capabilities: info.capabilities ?? [],
        supported_encodings: info.supportedEncodings ?? null,
        metadata: info.metadata ?? null,
        session_id: info.sessionId ?? null,
      };
    }),
  );

  client.on(
    "status",
    guard("status", (st) => {
      state.statusCount++;
      if (state.statusMessages.length < MAX_STATUS) {
        state.statusMessages.push({ level: st.level, message: st.message, id: st.id ?? null });
      }
    }),
  );

  client.on(
    "time",
    guard("time", (t) => {
      state.timeCount++;
      const ns = safeInt(t.timestamp);
      if (state.firstTimeNs === null) state.firstTimeNs = ns;
      state.lastTimeNs = ns;
    }),
  );

  client.on(
    "advertise",
    guard("advertise", (newChannels) => {
      for (const c of newChannels) {
        const ch = {
          id: c.id,
          topic: c.topic,
          encoding: c.encoding,
          schemaName: c.schemaName,
          schemaEncoding: c.schemaEncoding,
          schema: c.schema,
          subscribed: false,
          decoder: null,
        };
        channels.set(c.id, ch);
        const want = opts.stall || wanted.has(c.topic);
        if (!want) continue;
        const s = statsFor(c.topic);
        s.advertised = true;
        s.channel_id = c.id;
        s.encoding = c.encoding;
        s.schema_name = c.schemaName;
        s.schema_encoding = c.schemaEncoding ?? null;
        s.schema_len = typeof c.schema === "string" ? c.schema.length : null;
        try {
          ch.decoder = makeDecoder(ch);
          s.schema_error = null;
        } catch (err) {
          s.schema_error = errMsg(err);
          recordError(`topic ${c.topic}: cannot build decoder: ${s.schema_error}`);
        }
        const subId = client.subscribe(c.id);
        subscriptions.set(subId, c.id);
        ch.subscribed = true;
        s.subscribed = true;
      }
      scheduleStall(ws);
    }),
  );

  client.on(
    "unadvertise",
    guard("unadvertise", (ids) => {
      state.unadvertised += ids.length;
    }),
  );

  client.on("message", guard("message", onMessage));
}

connect();
