// The network and decode thread: owns the WebSocket (init message, low-latency channel), decodes
// the access units (PNG exactly by png.js; H.264 with the WebCodecs VideoDecoder and exact planes
// through VideoFrame.copyTo) and hands the newest decoded frame to the page when it asks for one
// ("want"). The page's thread is busy with WebGL; keeping the socket here means units are read
// as they arrive, so a slow renderer skips frames instead of letting them queue up (which would
// make the latency grow without bound).
//
// page → worker: {type: 'connect', url} | {type: 'subscribe', channels} | {type: 'unsubscribe'}
//                | {type: 'want'} | {type: 'gop', id, index} | {type: 'close'}
//                | {type: 'probe'} (subscribe until one unit arrives: its index and capture time)
// worker → page: {type: 'init', init} | {type: 'frame', image, meta} | {type: 'closed', gotInit}
//                | {type: 'anchor', index, captureUs}
//                | {type: 'dropped', frames} | {type: 'error', text} | {type: 'bytes', n}
//                | {type: 'skipped', n} | {type: 'received', n} | {type: 'gop', id, units}

import { decodePng } from './png.js';
import { frameToImage } from './planes.js';
import { parseUnit, isVideoCodec, FLAG_CONFIG, FLAG_KEY, FLAG_PNG } from './unit.js';

let ws = null;
let init = null;
let channels = 1;
let subscribed = false;
let credit = 0;
let latest = null; // {image, meta, transfer}
let decoder = null;
let waitKey = true;
let config = null;
let pngBusy = false;
let pngQueued = null;
let probing = false; // subscribed only to learn one unit's (index, capture time)
const metaByTs = new Map();
const history = []; // recent H.264 units {index, key, data}
const scratch = {};

const post = (m, transfer) => self.postMessage(m, transfer || []);
const error = (text) => post({ type: 'error', text });

function deliver(image, meta) {
  if (latest) post({ type: 'skipped', n: 1 });
  latest = { image, meta };
  flush();
}

function flush() {
  if (credit > 0 && latest) {
    credit--;
    const { image, meta } = latest;
    latest = null;
    post({ type: 'frame', image, meta }, [image.data.buffer]);
  }
}

function hasSps(b) {
  for (let i = 0; i + 3 < b.length; i++) {
    if (b[i] === 0 && b[i + 1] === 0 && (b[i + 2] === 1 || (b[i + 2] === 0 && b[i + 3] === 1))) {
      const o = b[i + 2] === 1 ? i + 3 : i + 4;
      if ((b[o] & 31) === 7) return true;
      i = o - 1;
    }
  }
  return false;
}

function makeDecoder() {
  if (decoder && decoder.state !== 'closed') {
    try { decoder.close(); } catch (_) { /* closed */ }
  }
  decoder = new VideoDecoder({
    output: async (frame) => {
      const meta = metaByTs.get(frame.timestamp) || { index: -1, captureUs: 0 };
      metaByTs.delete(frame.timestamp);
      try {
        const image = await frameToImage(frame, channels, scratch, init.codec.range === 'limited',
          (init.encoding && init.encoding.sample_bits) || 8);
        meta.format = image.format;
        meta.decodedAt = performance.timeOrigin + performance.now();
        if (subscribed) deliver(image, meta);
      } catch (e) {
        error(e.message);
      } finally {
        frame.close();
      }
    },
    error: (e) => {
      error(`${init.codec.name} decoder error: ${e.message}; waiting for the next key frame`);
      waitKey = true;
      if (subscribed) makeDecoder();
    },
  });
  decoder.configure({ codec: init.codec.codec_string, optimizeForLatency: true });
}

async function decodePngUnit(u, meta) {
  pngBusy = true;
  try {
    const img = await decodePng(u.payload);
    meta.decodedAt = performance.timeOrigin + performance.now();
    if (subscribed) deliver(img, meta);
  } catch (e) {
    error(`PNG frame ${u.index}: ${e.message}`);
  }
  pngBusy = false;
  if (pngQueued && subscribed) {
    const q = pngQueued;
    pngQueued = null;
    decodePngUnit(q.u, q.meta);
  }
}

function onBinary(buf) {
  if (probing) {
    const u = parseUnit(buf);
    // Not the parameter-set unit: the server keeps that one from the start of the stream.
    if (u && !(u.flags & FLAG_CONFIG)) {
      probing = false;
      if (!subscribed && ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: 'unsubscribe' }));
      post({ type: 'anchor', index: u.index, captureUs: u.captureUs });
    }
    if (!subscribed) return;
  }
  post({ type: 'received', n: 1 });
  post({ type: 'bytes', n: buf.byteLength });
  if (!subscribed) return;
  const u = parseUnit(buf);
  if (!u) { error('a binary message without the FCAU header'); return; }
  const meta = {
    index: u.index, captureUs: u.captureUs, flags: u.flags, bytes: buf.byteLength,
    source: 'lowlatency', receivedAt: performance.timeOrigin + performance.now(),
  };
  if (u.flags & FLAG_PNG) {
    meta.unit = u.payload.slice();
    if (pngBusy) {
      if (pngQueued) post({ type: 'skipped', n: 1 });
      pngQueued = { u, meta };
      return;
    }
    decodePngUnit(u, meta);
    return;
  }
  if (!isVideoCodec(init)) { error('a video unit on a PNG stream'); return; }
  if (u.flags & FLAG_CONFIG) { config = u.payload.slice(); return; }
  const key = (u.flags & FLAG_KEY) !== 0;
  if (waitKey && !key) return;
  let data = u.payload;
  // (H.264 only: HEVC key frames carry their VPS/SPS/PPS, AV1 ones their sequence header)
  if (key && config && init.codec.name === 'h264' && !hasSps(data)) {
    data = new Uint8Array(config.length + u.payload.length);
    data.set(config);
    data.set(u.payload, config.length);
  } else {
    data = data.slice();
  }
  history.push({ index: u.index, key, data });
  while (history.length > 240) history.shift();
  waitKey = false;
  const ts = Math.round((u.index * 1e6) / (init.fps || 30));
  metaByTs.set(ts, meta);
  if (metaByTs.size > 256) metaByTs.delete(metaByTs.keys().next().value);
  if (decoder.decodeQueueSize > 30) {
    // Far behind: drop until the next key frame instead of growing the delay.
    post({ type: 'skipped', n: 1 });
    waitKey = true;
    return;
  }
  decoder.decode(new EncodedVideoChunk({ type: key ? 'key' : 'delta', timestamp: ts, data }));
}

function stop() {
  subscribed = false;
  latest = null;
  pngQueued = null;
  if (decoder && decoder.state !== 'closed') {
    try { decoder.close(); } catch (_) { /* closed */ }
  }
  decoder = null;
}

self.onmessage = (e) => {
  const m = e.data;
  switch (m.type) {
    case 'connect': {
      if (ws) { ws.onclose = null; ws.close(); }
      stop();
      init = null;
      let gotInit = false;
      const s = new WebSocket(m.url);
      s.binaryType = 'arraybuffer';
      ws = s;
      s.onmessage = (ev) => {
        if (typeof ev.data !== 'string') { onBinary(ev.data); return; }
        let j;
        try { j = JSON.parse(ev.data); } catch (_) { error('a text message that is not JSON'); return; }
        if (!gotInit) {
          if (j.type !== 'init') { error(`expected the init message, got ${j.type}`); return; }
          gotInit = true;
          init = j;
          post({ type: 'init', init: j, text: ev.data });
        } else if (j.type === 'dropped') {
          waitKey = true;
          post({ type: 'dropped', frames: j.frames || 0 });
        } else if (j.type === 'error') {
          error(`server: ${j.message}`);
        }
      };
      s.onclose = () => {
        if (ws !== s) return;
        ws = null;
        stop();
        post({ type: 'closed', gotInit });
      };
      break;
    }
    case 'subscribe':
      probing = false;
      channels = m.channels;
      subscribed = true;
      waitKey = true;
      if (isVideoCodec(init)) makeDecoder();
      if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: 'subscribe', channel: 'lowlatency' }));
      break;
    case 'unsubscribe':
      stop();
      if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: 'unsubscribe' }));
      break;
    case 'probe':
      // One unit header for the HLS clock: (frame index, capture time) of the live stream.
      if (!subscribed && ws && ws.readyState === WebSocket.OPEN) {
        probing = true;
        ws.send(JSON.stringify({ type: 'subscribe', channel: 'lowlatency' }));
      }
      break;
    case 'want':
      credit = 1;
      flush();
      break;
    case 'gop': {
      // The units from the last key frame at or before `index` up to `index`.
      let k = -1;
      for (let i = 0; i < history.length; i++) {
        if (history[i].index > m.index) break;
        if (history[i].key) k = i;
      }
      const units = k < 0 ? [] : history.slice(k).filter((u) => u.index <= m.index).map((u) => ({ index: u.index, key: u.key, data: u.data }));
      post({ type: 'gop', id: m.id, units });
      break;
    }
    case 'close':
      stop();
      if (ws) { ws.onclose = null; ws.close(); ws = null; }
      break;
    default:
      break;
  }
};
