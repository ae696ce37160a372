// A real Foxglove client for the live-view test (tests/tests/live_view.rs): the WebSocket
// protocol client Foxglove's own tools use (@foxglove/ws-protocol over `ws`), and Foxglove's ROS 2
// decoder (@foxglove/rosmsg parses each channel's schema, @foxglove/rosmsg2-serialization decodes
// every message with it).
//
// Usage: node client.mjs URL WINDOW_S CONNECT_TIMEOUT_S
// Connects (retrying until the server listens), subscribes to every channel it advertises, counts
// and decodes every message of a WINDOW_S window that starts with the first sample, tries once to
// publish on the command topic (the server must refuse), and prints one JSON object:
// { server: { name, capabilities }, refusals: [status texts], window_s,
//   channels: { "/fes/sample": { schema_name, count, decode_errors, first_error,
//                                seq_first, seq_last, seq_gaps, seq_repeats }, ... } }
// Exits 2 on trouble (no connection, no sample) with a message on stderr.

// The three @foxglove packages are CommonJS: Node only gives them to ES modules whole.
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const [url, windowArg, connectArg] = process.argv.slice(2);
const windowMs = Number(windowArg) * 1000;
const connectDeadline = Date.now() + Number(connectArg) * 1000;
if (!url || !(windowMs > 0) || !(Number(connectArg) > 0)) {
  console.error("usage: node client.mjs URL WINDOW_S CONNECT_TIMEOUT_S");
  process.exit(2);
}

function fail(why) {
  console.error(`foxglove-client: ${why}`);
  process.exit(2);
}

// The Foxglove SDK's server (the `foxglove` crate) names protocol v1 `foxglove.sdk.v1`, where this
// client says `foxglove.websocket.v1`; the messages are the same (channels advertised with their
// schema inline). Its newer `foxglove.sdk.v1.1` moves schemas to a table this client cannot read,
// so it is not offered.
const SUBPROTOCOL = "foxglove.sdk.v1";

const server = { name: null, capabilities: null };
const refusals = [];
const bySubscription = new Map();
const channels = {};
let windowStart = null;

let client = null;

// Attaches every handler to a new client, before its socket opens: the server sends its
// serverInfo and advertisements at once, and a handler attached after `open` would miss them.
function watch(client) {
  client.on("serverInfo", (info) => {
    server.name = info.name;
    server.capabilities = info.capabilities;
  });
  client.on("status", (s) => {
    if (s.level === 2) refusals.push(s.message);
  });

  client.on("advertise", (advertised) => {
    for (const ch of advertised) {
      const stats = {
        schema_name: ch.schemaName,
        encoding: ch.encoding,
        count: 0,
        decode_errors: 0,
        first_error: null,
        seq_first: null,
        seq_last: null,
        seq_gaps: 0,
        seq_repeats: 0,
      };
      channels[ch.topic] = stats;
      let reader = null;
      try {
        reader = new MessageReader(parse(ch.schema, { ros2: true }));
      } catch (e) {
        stats.first_error = `schema: ${e.message}`;
      }
      bySubscription.set(client.subscribe(ch.id), { topic: ch.topic, stats, reader });
    }
  });

  client.on("message", ({ subscriptionId, data }) => {
    const sub = bySubscription.get(subscriptionId);
    if (!sub) return;
    if (windowStart === null) {
      if (sub.topic !== "/fes/sample") return;
      windowStart = Date.now();
      setTimeout(finish, windowMs);
      // Try what a browser must never do: publish on the command topic.
      client.advertise({ topic: "/fes/command", encoding: "cdr", schemaName: "fes_msgs/msg/Command" });
    }
    const { stats, reader } = sub;
    stats.count += 1;
    let msg;
    try {
      if (!reader) throw new Error("no schema");
      msg = reader.readMessage(data);
      if (reader.lastReadByteLength() !== data.byteLength || reader.lastReadHadTrailingBytes()) {
        throw new Error(`read ${reader.lastReadByteLength()} of ${data.byteLength} bytes`);
      }
    } catch (e) {
      stats.decode_errors += 1;
      stats.first_error ??= e.message;
      return;
    }
    const seq = Number(msg.seq);
    if (stats.seq_first === null) stats.seq_first = seq;
    else if (seq > stats.seq_last + 1) stats.seq_gaps += seq - stats.seq_last - 1;
    else if (seq <= stats.seq_last) stats.seq_repeats += 1;
    stats.seq_last = Math.max(seq, stats.seq_last ?? seq);
  });
}

// One connection attempt; resolves with the client once its socket is open.
function open() {
  return new Promise((resolve, reject) => {
    const attempt = new FoxgloveClient({ ws: new WebSocket(url, [SUBPROTOCOL]) });
    watch(attempt);
    let opened = false;
    attempt.on("open", () => {
      opened = true;
      resolve(attempt);
    });
    attempt.on("error", (e) => {
      if (opened) fail(`${url}: ${e.message ?? e}`);
      else reject(e);
    });
  });
}

for (;;) {
  try {
    client = await open();
    break;
  } catch (e) {
    if (Date.now() > connectDeadline) fail(`cannot connect to ${url}: ${e.message}`);
    await new Promise((r) => setTimeout(r, 200));
  }
}

function finish() {
  const out = { server, refusals, window_s: (Date.now() - windowStart) / 1000, channels };
  process.stdout.write(JSON.stringify(out) + "\n");
  client.close();
  process.exit(0);
}

// A hang guard: no sample within the connect timeout after connecting is trouble.
setTimeout(() => {
  if (windowStart === null) {
    const seen = Object.entries(channels).map(([t, c]) => `${t} ${c.count}`);
    fail(`no sample from ${url} within ${connectArg} s of connecting; server ${JSON.stringify(server)}, channels: ${seen.join(", ") || "none advertised"}`);
  }
}, Number(connectArg) * 1000);
