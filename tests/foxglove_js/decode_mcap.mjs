// Decodes every message of an MCAP file with Foxglove's own TypeScript libraries (@mcap/core to
// read the file, @foxglove/rosmsg to parse each ros2msg schema, @foxglove/rosmsg2-serialization to
// decode the CDR, as Foxglove does) and prints per topic: messages, decoded, failed, with trailing bytes.
// Usage: node decode_mcap.mjs FILE.mcap   (run from a directory whose node_modules has package.json's deps)
import { readFileSync } from "node:fs";
import { McapStreamReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { decompress } from "fzstd";

const data = readFileSync(process.argv[2]);
const reader = new McapStreamReader({
  decompressHandlers: { zstd: (buf, size) => decompress(buf, new Uint8Array(Number(size))) },
  validateCrcs: true,
});
reader.append(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
const schemas = new Map(), channels = new Map(), topics = {};
const errors = {};
let record;
while ((record = reader.nextRecord()) !== undefined) {
  if (record.type === "Schema") schemas.set(record.id, record);
  else if (record.type === "Channel") {
    const schema = schemas.get(record.schemaId);
    let msgReader = null, why = null;
    try {
      if (schema.encoding !== "ros2msg" || record.messageEncoding !== "cdr") throw new Error(`${schema.encoding}/${record.messageEncoding}`);
      msgReader = new MessageReader(parse(new TextDecoder().decode(schema.data), { ros2: true }));
    } catch (e) { why = String(e); }
    channels.set(record.id, { topic: record.topic, msgReader, why });
  } else if (record.type === "Message") {
    const ch = channels.get(record.channelId);
    const t = (topics[ch.topic] ??= { messages: 0, decoded: 0, failed: 0, trailing: 0 });
    t.messages++;
    try {
      if (!ch.msgReader) throw new Error(ch.why);
      ch.msgReader.readMessage(record.data);
      t.decoded++;
      if (ch.msgReader.lastReadHadTrailingBytes()) t.trailing++;
    } catch (e) { t.failed++; errors[ch.topic] = String(e).slice(0, 200); }
  }
}
console.log(JSON.stringify({ complete: reader.done(), topics, errors }));
