// The live view's test client (tests/tests/live.rs), built on what the Foxglove app itself uses:
// @foxglove/ws-protocol's FoxgloveClient, @foxglove/rosmsg's schema parser and
// @foxglove/rosmsg2-serialization's MessageReader.
//
//   node client.mjs URL OUT MODE
//     read   subscribe to every advertised channel, decode every message with its advertised
//            schema; when the server closes, write OUT (JSON): channels, serverInfo, per topic
//            the decoded messages (float64 values as their 16 hex digits, bit for bit), time
//            frames, status messages
//     stall  subscribe to every channel, then never read again (a slow viewer); OUT says
//            {"subscribed": N} once the subscriptions are sent
//     bad    send bad input (malformed JSON, an unknown op, an unknown channel id, a duplicate
//            subscription id, a binary message), and connect once without the subprotocol;
//            write the status messages and the refused handshake to OUT
// the @foxglove packages are CommonJS: their exports come as the default export
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";
import { writeFileSync } from "node:fs";

const { FoxgloveClient } = wsProtocol;
const { parse } = rosmsg;
const { MessageReader } = rosmsg2;

const [url, out, mode] = process.argv.slice(2);
if (!url || !out || !["read", "stall", "bad"].includes(mode)) {
  console.error("usage: node client.mjs URL OUT read|stall|bad");
  process.exit(2);
}
const GIVE_UP_MS = 120_000;
const started = Date.now();
setTimeout(() => fail(`no end of the stream within ${GIVE_UP_MS} ms`), GIVE_UP_MS).unref();

function fail(why) {
  console.error(`live client (${mode}): ${why}`);
  process.exit(1);
}

// a float64 as its IEEE bits (16 hex digits): exact, -0 and NaN included
const bits = new DataView(new ArrayBuffer(8));
function hex(x) {
  bits.setFloat64(0, x);
  return bits.getBigUint64(0).toString(16).padStart(16, "0");
}

// the decoded message as JSON, the field types read off the parsed schema
function plain(value, fields, defs) {
  const o = {};
  for (const f of fields) {
    if (f.isConstant) continue;
    const v = value[f.name];
    if (f.isComplex) {
      const sub = defs.get(f.type);
      o[f.name] = f.isArray ? Array.from(v, (e) => plain(e, sub, defs)) : plain(v, sub, defs);
    } else if (f.type === "float64" || f.type === "float32") {
      o[f.name] = f.isArray ? Array.from(v, hex) : hex(v);
    } else if (typeof v === "bigint") {
      o[f.name] = v.toString();
    } else {
      o[f.name] = f.isArray ? Array.from(v, (e) => (typeof e === "bigint" ? e.toString() : e)) : v;
    }
  }
  return o;
}

// connects, retrying while the server is not up yet
function connect(onClient) {
  const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  ws.once("error", (e) => {
    if (Date.now() - started > GIVE_UP_MS) fail(`cannot connect to ${url}: ${e.message}`);
    setTimeout(() => connect(onClient), 100);
  });
  // ws is a browser-style WebSocket (binaryType, onmessage, ...), what FoxgloveClient takes;
  // handed over on open, before any message is dispatched
  ws.once("open", () => onClient(new FoxgloveClient({ ws }), ws));
}

const got = { mode, channels: [], serverInfo: null, messages: {}, time: [], status: [] };

connect((client, ws) => {
  const readers = new Map();
  client.on("serverInfo", (i) => (got.serverInfo = i));
  client.on("status", (s) => got.status.push({ level: s.level, message: s.message }));
  client.on("error", (e) => console.error(`live client: ${e?.message ?? e}`));
  client.on("time", ({ timestamp }) => got.time.push(timestamp.toString()));
  client.on("advertise", (channels) => {
    for (const c of channels) {
      got.channels.push({
        id: c.id,
        topic: c.topic,
        encoding: c.encoding,
        schemaName: c.schemaName,
        schemaEncoding: c.schemaEncoding,
      });
      if (mode === "bad") continue;
      const defs = parse(c.schema, { ros2: true });
      const byName = new Map(defs.filter((d) => d.name).map((d) => [d.name, d.definitions]));
      const sub = client.subscribe(c.id);
      readers.set(sub, { topic: c.topic, reader: new MessageReader(defs), fields: defs[0].definitions, byName });
      got.messages[c.topic] = [];
    }
    if (mode === "stall") {
      // never read again: what the server sends piles up in its queue for this client
      writeFileSync(out, JSON.stringify({ subscribed: readers.size }));
      setImmediate(() => ws._socket.pause());
      // a paused socket does not keep node's event loop alive: this does, until killed
      setInterval(() => {}, 1000);
    }
    if (mode === "bad") sendBad(ws, channels);
  });
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    // the bad client's one valid subscription (id 2) is not read
    if (mode === "bad") return;
    const r = readers.get(subscriptionId);
    if (!r) return fail(`a message of unknown subscription ${subscriptionId}`);
    const m = r.reader.readMessage(data);
    got.messages[r.topic].push({ timestamp: timestamp.toString(), ...plain(m, r.fields, r.byName) });
  });
  client.on("close", (ev) => {
    if (mode === "stall") console.error(`live client (stall): the server closed (${ev?.code} ${ev?.reason ?? ""})`);
    if (mode !== "stall") writeFileSync(out, JSON.stringify(got));
    process.exit(0);
  });
});

function sendBad(ws, channels) {
  const first = channels[0].id;
  const unknown = Math.max(...channels.map((c) => c.id)) + 100;
  ws.send("{this is not json");
  ws.send(JSON.stringify({ op: "callService", serviceId: 1 }));
  ws.send(JSON.stringify({ op: "subscribe", subscriptions: [{ id: 1, channelId: unknown }] }));
  ws.send(JSON.stringify({ op: "subscribe", subscriptions: [{ id: 2, channelId: first }] }));
  ws.send(JSON.stringify({ op: "subscribe", subscriptions: [{ id: 2, channelId: first + 1 }] }));
  ws.send(Buffer.from([1, 0, 0, 0, 0]));
  // a handshake without the subprotocol is refused, with what to offer
  const plainWs = new WebSocket(url);
  plainWs.on("unexpected-response", (_req, res) => {
    let body = "";
    res.on("data", (d) => (body += d));
    res.on("end", () => {
      got.refused = { status: res.statusCode, body };
      setTimeout(() => {
        writeFileSync(out, JSON.stringify(got));
        process.exit(0);
      }, 500);
    });
  });
  plainWs.on("error", () => {});
}
