// A Foxglove WebSocket client for the bridge test: connect, record the advertisements,
// subscribe to the topics asked for, decode their CDR with the advertised ros2msg schema,
// print one JSON object per line, disconnect.
//
//   node client.js ws://127.0.0.1:8765 /joint_states,/ball/state,/camera/left/image_raw 20 30
//   (url, topics, messages per topic before disconnecting, timeout in seconds)
//   node client.js ws://127.0.0.1:8765 '*' 0 20 count
//   (every topic, until the timeout; print only the counts: the bridge benchmark)
//
// foxglove-sdk's server speaks the subprotocol "foxglove.sdk.v1" and refuses
// "foxglove.websocket.v1" alone; the WebSocket offers both.
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");

const [url, topicList, countText, timeoutText] = process.argv.slice(2);
const everything = topicList === "*";
const wanted = new Set(everything ? [] : (topicList || "").split(",").filter(Boolean));
const countOnly = process.argv[6] === "count";
const bytesByTopic = new Map();
const perTopic = Number(countText || 10);
const timeoutMs = 1000 * Number(timeoutText || 30);

function emit(object) {
  process.stdout.write(JSON.stringify(object, (key, value) => {
    if (typeof value === "bigint") return value.toString();
    if (ArrayBuffer.isView(value)) return Array.from(value);
    return value;
  }) + "\n");
}

// Large byte arrays (image data) are summarised: length and the sum of the bytes.
function summarise(message) {
  if (message && message.data instanceof Uint8Array && message.data.length > 64) {
    let sum = 0;
    for (const byte of message.data) sum += byte;
    const { data, ...rest } = message;
    return { ...rest, data_length: data.length, data_sum: sum };
  }
  return message;
}

const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const subscriptions = new Map(); // subscription id -> { topic, reader }
const received = new Map(); // topic -> count
let closing = false;

function finish(reason) {
  if (closing) return;
  closing = true;
  emit({ event: "closing", reason });
  client.close();
}

const timer = setTimeout(() => finish("timeout"), timeoutMs);

client.on("open", () => emit({ event: "open", protocol: ws.protocol }));
client.on("serverInfo", (info) => emit({ event: "serverInfo", name: info.name,
  capabilities: info.capabilities, supportedEncodings: info.supportedEncodings }));
client.on("advertise", (channels) => {
  for (const channel of channels) {
    emit({ event: "advertise", id: channel.id, topic: channel.topic, encoding: channel.encoding,
      schemaName: channel.schemaName, schemaEncoding: channel.schemaEncoding,
      schema: channel.schema });
    if (everything) wanted.add(channel.topic);
    if (!wanted.has(channel.topic) || closing) continue;
    let reader;
    try {
      reader = new MessageReader(parse(channel.schema, { ros2: true }));
    } catch (error) {
      emit({ event: "error", topic: channel.topic, error: String(error) });
      continue;
    }
    const id = client.subscribe(channel.id);
    subscriptions.set(id, { topic: channel.topic, reader });
    received.set(channel.topic, 0);
    emit({ event: "subscribe", topic: channel.topic, subscription: id });
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const entry = subscriptions.get(subscriptionId);
  if (!entry || closing) return;
  const count = received.get(entry.topic);
  if (countOnly) {
    received.set(entry.topic, count + 1);
    bytesByTopic.set(entry.topic, (bytesByTopic.get(entry.topic) || 0) + data.byteLength);
    return;
  }
  if (count >= perTopic) return;
  let value;
  try {
    value = summarise(entry.reader.readMessage(data));
  } catch (error) {
    emit({ event: "error", topic: entry.topic, error: String(error) });
    return;
  }
  received.set(entry.topic, count + 1);
  emit({ event: "message", topic: entry.topic, logTime: timestamp, bytes: data.byteLength,
    value });
  if (received.size === wanted.size && [...received.values()].every((n) => n >= perTopic)) {
    finish("done");
  }
});
client.on("error", (error) => emit({ event: "error", error: String(error && error.message) }));
client.on("close", (event) => {
  clearTimeout(timer);
  if (countOnly) {
    emit({ event: "counts", messages: Object.fromEntries(received),
      bytes: Object.fromEntries(bytesByTopic) });
  }
  emit({ event: "closed", code: event && event.code });
  process.exit(0);
});
