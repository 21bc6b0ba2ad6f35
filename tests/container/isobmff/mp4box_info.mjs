// mp4box.js (GPAC's JavaScript MP4Box, npm `mp4box`): what an independent ISOBMFF parser reads
// from a file. Prints one JSON object: the primary item and handler, every item's id, name, type
// and content type, and per track its codec, timescale, duration, each sample's size and decode
// time, the SHA-256 of its samples' bytes in order, and its sample groups. Parser warnings go to
// stderr, which the test asserts is empty.
//   node mp4box_info.mjs MP4BOX_DIR FILE
import { readFileSync } from "node:fs";
import { createHash } from "node:crypto";
import { pathToFileURL } from "node:url";

const [dir, path] = process.argv.slice(2);
const { createFile } = await import(pathToFileURL(`${dir}/dist/mp4box.all.mjs`).href);
const data = readFileSync(path);
const buf = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
buf.fileStart = 0;
const file = createFile();
let info = null;
let error = null;
const samples = {};
file.onError = (e) => { error = String(e); };
file.onReady = (i) => {
  info = i;
  for (const t of i.tracks) {
    samples[t.id] = [];
    file.setExtractionOptions(t.id, null, { nbSamples: 1e9 });
  }
  file.start();
};
file.onSamples = (id, _user, s) => { samples[id].push(...s); };
file.appendBuffer(buf);
file.flush();
if (info === null) {
  console.log(JSON.stringify({ error: error ?? "not ready" }));
  process.exit(1);
}
const out = { error, brands: info.brands, fragmented: info.isFragmented, handler: file.meta.hdlr.handler,
  primary: file.meta.pitm.item_id, items: [], tracks: [] };
for (const i of file.meta.iinf.item_infos) out.items.push([i.item_ID, i.item_name, i.item_type, i.content_type]);
for (const t of info.tracks) {
  const trak = file.getTrackById(t.id);
  const stbl = trak.mdia.minf.stbl;
  const hash = createHash("sha256");
  for (const s of samples[t.id]) hash.update(s.data);
  out.tracks.push({ id: t.id, codec: t.codec, timescale: t.timescale, duration: t.duration, handlerName: trak.mdia.hdlr.name,
    samples: samples[t.id].length, sizes: samples[t.id].map((s) => s.size), times: samples[t.id].map((s) => s.dts),
    sha256: hash.digest("hex"), groupings: (stbl.sgpds || []).map((g) => g.grouping_type) });
}
console.log(JSON.stringify(out));
