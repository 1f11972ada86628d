// Where decoded frames come from:
//
// * the low-latency channel — in worker.js (WebSocket, PNG and WebCodecs decoding off the page's
//   thread);
// * HlsSource — the live HLS playlist through hls.js (or the browser's native HLS), frames taken
//   from the <video> element with `new VideoFrame(video)` + copyTo() (exact planes, unlike a
//   canvas draw).
//
// Both call `sink(image, meta)` with image = {width, height, channels, data} (the encoded-image
// bytes) and meta = {index, captureUs, receivedAt, decodedAt, bytes, source} (times in ms since the epoch).

import { pngSupported } from './png.js';
import { frameToImage } from './planes.js';
import { VIDEO_CODECS } from './unit.js';

/** Wall-clock now in µs since the Unix epoch (sub-millisecond). */
export function nowUs() {
  return (performance.timeOrigin + performance.now()) * 1000;
}

const CODEC_NAMES = { h264: 'H.264', hevc: 'HEVC', av1: 'AV1' };

/** Can this browser decode the stream's codec on the low-latency channel? {ok, reason}. */
export async function lowLatencySupport(init) {
  const name = init.codec && init.codec.name;
  if (name === 'png') {
    return pngSupported() ? { ok: true }
      : { ok: false, reason: 'this browser has no DecompressionStream, needed to read the PNG frames' };
  }
  if (VIDEO_CODECS.includes(name)) {
    if (typeof VideoDecoder !== 'function') {
      return { ok: false, reason: 'this browser has no WebCodecs VideoDecoder (it needs a secure context: https or localhost)' };
    }
    const codec = init.codec.codec_string;
    try {
      const r = await VideoDecoder.isConfigSupported({ codec, optimizeForLatency: true });
      return r.supported ? { ok: true } : { ok: false, reason: `WebCodecs cannot decode ${CODEC_NAMES[name]} (${codec}) in this browser` };
    } catch (e) {
      return { ok: false, reason: `WebCodecs refuses ${codec}: ${e.message}` };
    }
  }
  return { ok: false, reason: `unknown codec ${JSON.stringify(name)}` };
}

/** Can this browser play the stream's HLS? {ok, reason, native}. */
export function hlsSupport(init, Hls) {
  if (!init.hls) return { ok: false, reason: `the server offers no HLS for the ${init.codec && init.codec.name} codec` };
  if (typeof VideoFrame !== 'function') {
    return { ok: false, reason: 'this browser has no WebCodecs VideoFrame, needed to read exact pixels from video' };
  }
  const codec = init.codec.codec_string || 'avc1.64001f';
  const mse = window.MediaSource || window.ManagedMediaSource;
  if (Hls && Hls.isSupported() && mse && mse.isTypeSupported(`video/mp4; codecs="${codec}"`)) {
    return { ok: true, native: false };
  }
  const v = document.createElement('video');
  // native HLS (Safari, and Chromium's own player where it has one) plays only codecs the
  // element decodes: fMP4 segments are asked about as MP4
  const decodes = init.hls_format !== 'fmp4' || v.canPlayType(`video/mp4; codecs="${codec}"`) !== '';
  if (v.canPlayType('application/vnd.apple.mpegurl') && decodes) return { ok: true, native: true };
  return { ok: false, reason: `this browser cannot play HLS with ${codec} (no MSE support and no native HLS)` };
}

/** The offset fringecast's MPEG-TS segmenter adds to every PTS (crates/codec video/hls.rs). */
export const TS_OFFSET_TICKS = 126000;

/** PTS (90 kHz) of the first video PES of an MPEG-TS segment, or null. */
export function firstVideoPts(buf) {
  const b = new Uint8Array(buf);
  for (let o = 0; o + 188 <= b.length; o += 188) {
    if (b[o] !== 0x47) return null;
    const pusi = b[o + 1] & 0x40;
    const afc = (b[o + 3] >> 4) & 3;
    let p = o + 4;
    if (afc === 3) p += 1 + b[p];
    if (!pusi || afc === 0 || afc === 2 || p + 14 > o + 188) continue;
    if (b[p] === 0 && b[p + 1] === 0 && b[p + 2] === 1 && (b[p + 3] & 0xf0) === 0xe0 && b[p + 7] & 0x80) {
      const q = p + 9;
      return ((b[q] >> 1) & 7) * 2 ** 30 + b[q + 1] * 2 ** 22 + (b[q + 2] >> 1) * 2 ** 15 + b[q + 3] * 2 ** 7 + (b[q + 4] >> 1);
    }
  }
  return null;
}

/**
 * PTS (90 kHz) of the first sample of an fMP4 fragment (`moof`: `tfdt` plus the first
 * sample's composition offset), or null. fringecast's fMP4 keeps the access units' own times,
 * with no offset (crates/video fmp4.rs).
 */
export function firstFmp4Pts(buf) {
  const v = new DataView(buf instanceof ArrayBuffer ? buf : buf.buffer, buf.byteOffset || 0, buf.byteLength);
  const boxes = (from, to) => {
    const out = [];
    for (let o = from; o + 8 <= to;) {
      let size = v.getUint32(o);
      const type = String.fromCharCode(v.getUint8(o + 4), v.getUint8(o + 5), v.getUint8(o + 6), v.getUint8(o + 7));
      let head = 8;
      if (size === 1 && o + 16 <= to) { size = Number(v.getBigUint64(o + 8)); head = 16; }
      if (size < head || o + size > to) break;
      out.push({ type, body: o + head, end: o + size });
      o += size;
    }
    return out;
  };
  const moof = boxes(0, v.byteLength).find((b) => b.type === 'moof');
  const traf = moof && boxes(moof.body, moof.end).find((b) => b.type === 'traf');
  if (!traf) return null;
  const inner = boxes(traf.body, traf.end);
  const tfdt = inner.find((b) => b.type === 'tfdt');
  if (!tfdt) return null;
  const dts = v.getUint8(tfdt.body) === 1 ? Number(v.getBigUint64(tfdt.body + 4)) : v.getUint32(tfdt.body + 4);
  let cto = 0;
  const trun = inner.find((b) => b.type === 'trun');
  if (trun) {
    const version = v.getUint8(trun.body);
    const flags = v.getUint32(trun.body) & 0xffffff;
    let at = trun.body + 8;
    if (flags & 0x1) at += 4; // data offset
    if (flags & 0x4) at += 4; // first sample flags
    if (flags & 0x100) at += 4;
    if (flags & 0x200) at += 4;
    if (flags & 0x400) at += 4;
    if (flags & 0x800 && at + 4 <= trun.end) cto = version === 1 ? v.getInt32(at) : v.getUint32(at);
  }
  return dts + cto;
}

export class HlsSource {
  /**
   * `anchor()` returns the latest {index, captureUs} of a low-latency unit (or null): with the
   * segments' PTS (`pts = round(index·90000/fps) + 1.4 s`, read from each segment's first PES and
   * hls.js's media time of that segment) it gives each shown frame's index and capture time (the
   * capture thread is paced at exactly 1/fps).
   */
  constructor(init, url, video, sink, events, Hls, token, anchor, rendition) {
    this.init = init;
    this.url = url;
    this.video = video;
    this.sink = sink;
    this.events = events;
    this.Hls = Hls;
    this.token = token;
    this.closed = false;
    this.scratch = {};
    this.busy = false;
    this.hls = null;
    this.anchor = anchor || (() => null);
    // a ladder's rendition to stay on (`?rendition=NAME`); none: hls.js switches by bandwidth
    this.rendition = rendition || null;
    this.frags = new Map(); // sn → {pts: first PTS (90 kHz), start, end: media time (s)}
    // fMP4 segments (and LL-HLS parts) carry the access units' own PTS; MPEG-TS ones 1.4 s more
    this.fmp4 = init.hls_format === 'fmp4';
    this.ptsOffset = this.fmp4 ? 0 : TS_OFFSET_TICKS;
  }

  start(channels, native) {
    this.channels = channels;
    const v = this.video;
    v.muted = true;
    v.playsInline = true;
    v.autoplay = true;
    if (!native) {
      const token = this.token;
      this.hls = new this.Hls({
        // Stay close to the live edge: fringecast's segments are one GOP (about a second);
        // with Low-Latency HLS (init.ll_hls) hls.js loads the parts and blocks on reloads.
        lowLatencyMode: true,
        // (LL-HLS: hls.js keeps PART-HOLD-BACK, three parts, behind the live edge)
        ...(this.init.ll_hls ? {} : { liveSyncDuration: 1.0, liveMaxLatencyDuration: 4.0 }),
        maxLiveSyncPlaybackRate: 1.5,
        backBufferLength: 4,
        enableWorker: true,
        xhrSetup: token ? (xhr) => xhr.setRequestHeader('Authorization', `Bearer ${token}`) : undefined,
      });
      this.hls.on(this.Hls.Events.FRAG_LOADED, (_, d) => {
        const st = d.part ? d.part.stats : d.frag && d.frag.stats; // (a part's own bytes)
        const n = st ? st.total || st.loaded : 0;
        if (n) this.events.bytes(n);
        // hls.js's estimate of the network's rate (what its rendition choice follows)
        if (this.events.estimate && Number.isFinite(this.hls.bandwidthEstimate)) this.events.estimate(this.hls.bandwidthEstimate);
        // The segment's first PTS, to map media time back to stream PTS (hls.js re-bases the
        // timeline and closes gaps between segments, so one global offset drifts). With parts,
        // the segment's first part gives it; later parts only extend its media range.
        if (d.part && d.part.index > 0) return;
        const pts = d.payload ? (this.fmp4 ? firstFmp4Pts(d.payload) : firstVideoPts(d.payload)) : null;
        if (pts !== null && d.frag) {
          this.frags.set(d.frag.sn, { pts, start: null, end: null });
          while (this.frags.size > 32) this.frags.delete(this.frags.keys().next().value);
        }
      });
      // fMP4: hls.js keeps the samples' own times and shifts them by an initPTS it may remap
      // at a segment's start (when the playlist's times drift from the media's, e.g. after
      // dropped captures); each segment's media start is its first PTS less the initPTS in
      // force when it was parsed.
      this.hls.on(this.Hls.Events.INIT_PTS_FOUND, (_, d) => {
        if (Number.isFinite(d.initPTS) && d.timescale > 0) this.initPts = d.initPTS / d.timescale;
      });
      this.hls.on(this.Hls.Events.FRAG_PARSED, (_, d) => {
        const e = d.frag && this.frags.get(d.frag.sn);
        if (!e) return;
        if (this.fmp4) {
          if (e.start === null && Number.isFinite(this.initPts)) {
            e.start = e.pts / 90000 - this.initPts;
            e.end = e.start + d.frag.duration;
          }
        } else if (Number.isFinite(d.frag.startPTS)) {
          e.start = d.frag.startPTS;
          e.end = d.frag.endPTS;
        }
      });
      // An adaptive ladder (init.ladder, a master playlist): hls.js picks a rendition by
      // measured bandwidth, or stays on the one asked for; the stats name the one playing.
      this.hls.on(this.Hls.Events.MANIFEST_PARSED, (_, d) => {
        const levels = d.levels || [];
        if (!this.rendition || levels.length < 2) return;
        const i = levels.findIndex((l) => l.name === this.rendition);
        if (i < 0) {
          this.events.error(`no rendition named ${JSON.stringify(this.rendition)}: the ladder has ${levels.map((l) => l.name).join(', ')}`);
          return;
        }
        this.hls.currentLevel = i;
      });
      this.hls.on(this.Hls.Events.LEVEL_SWITCHED, (_, d) => {
        const l = this.hls.levels && this.hls.levels[d.level];
        if (l && this.events.rendition) this.events.rendition({ name: l.name || `level ${d.level}`, bandwidth: l.bitrate });
      });
      this.hls.on(this.Hls.Events.ERROR, (_, d) => {
        if (!d.fatal) return;
        this.events.error(`HLS: ${d.type} ${d.details}`);
        if (d.type === this.Hls.ErrorTypes.MEDIA_ERROR) this.hls.recoverMediaError();
        else if (!this.closed) {
          // (a playlist not there yet, e.g. 503 before a new server's first segment: load it
          // again; startLoad alone resumes fragments, not the manifest)
          const manifest = /^manifest/.test(d.details || '');
          setTimeout(() => {
            if (this.closed) return;
            if (manifest) this.hls.loadSource(this.url);
            else this.hls.startLoad();
          }, 1000);
        }
      });
      this.hls.loadSource(this.url);
      this.hls.attachMedia(v);
    } else {
      v.src = this.url;
    }
    const play = () => v.play().catch(() => {});
    v.addEventListener('canplay', play);
    play();
    this._tick();
  }

  _tick() {
    if (this.closed) return;
    const v = this.video;
    if (typeof v.requestVideoFrameCallback === 'function') {
      v.requestVideoFrameCallback((now, md) => { this.lastRvfc = performance.now(); this._grab(md); this._tick(); });
      // Some engines (WebKitGTK with the element off screen) play without calling back:
      // then poll once per animation frame, with the frame's own timestamp.
      if (!this.watchdog) {
        this.watchdog = setInterval(() => {
          if (this.closed) { clearInterval(this.watchdog); return; }
          if (!v.paused && performance.now() - (this.lastRvfc || 0) > 1000) this._grab(null);
        }, 1000 / (this.init.fps || 30));
      }
    } else {
      requestAnimationFrame(() => { this._grab(null); this._tick(); });
    }
  }

  /** Capture time (µs) and index of the frame at `mediaTime`, and how they were found. */
  _captureUs(mediaTime) {
    const h = this.hls;
    const fps = this.init.fps || 30;
    const a = this.anchor();
    // The segment whose media holds `mediaTime`. fMP4 (and so every LL-HLS part): the latest
    // segment started by then, whatever its end: a segment's `end` is set when its first part
    // is parsed, from hls.js's duration of the segment at that time, which for a segment still
    // being written is the parts listed so far (one part, 200 ms): the frames of its later
    // parts fell outside every segment and took the fallbacks below, whose frame index is not
    // the stream's. MPEG-TS: the segment whose [startPTS, endPTS) holds it.
    let seg = null;
    for (const e of this.frags.values()) {
      if (e.start === null || mediaTime < e.start - 0.002) continue;
      if (!this.fmp4 && mediaTime >= e.end - 0.002) continue;
      if (!seg || e.start > seg.start) seg = e;
    }
    // (the frame index follows from the PTS alone; its capture time needs the low-latency
    // channel's anchor, else the playlist's program date time stands in: a page fed by a CDN)
    let ptsIndex;
    if (seg && Number.isFinite(mediaTime)) {
      const pts = seg.pts + Math.round((mediaTime - seg.start) * 90000);
      ptsIndex = Math.round(((pts - this.ptsOffset) * fps) / 90000);
      if (a) return { us: a.captureUs + ((ptsIndex - a.index) * 1e6) / fps, how: 'pts', index: ptsIndex };
    }
    // (fMP4 before any segment's first part was seen: hls.js's initPTS alone maps media time
    // back to the samples' PTS, as long as it has not been remapped since)
    if (this.fmp4 && a && Number.isFinite(this.initPts) && Number.isFinite(mediaTime)) {
      const index = Math.round((mediaTime + this.initPts) * fps);
      return { us: a.captureUs + ((index - a.index) * 1e6) / fps, how: 'pts', index };
    }
    const at = (r) => (ptsIndex === undefined ? r : { ...r, index: ptsIndex });
    if (h && h.playingDate) return at({ us: h.playingDate.getTime() * 1000, how: 'program-date-time' });
    if (h && Number.isFinite(h.latency) && h.latency > 0) return at({ us: nowUs() - h.latency * 1e6, how: 'live-edge' });
    return at({ us: 0, how: 'unknown' });
  }

  async _grab(md) {
    const v = this.video;
    if (this.busy || v.readyState < 2 || !v.videoWidth) return;
    this.busy = true;
    let frame = null;
    try {
      frame = new VideoFrame(v);
      // Without a frame callback: the frame's own timestamp where it is a media time (inside
      // the buffered media), else the element's clock. (WebKitGTK's currentTime moves in steps
      // of about 3 s while its frames' timestamps move frame by frame: the clock put the index
      // up to 2.8 s off, and CI saw a frame 15 frames from its index.)
      const ts = frame.timestamp / 1e6;
      const timeHow = md ? 'frame-callback' : (inBuffered(v.buffered, ts, 0.1) ? 'frame-timestamp' : 'element-clock');
      const mediaTime = md ? md.mediaTime : timeHow === 'frame-timestamp' ? ts : v.currentTime;
      const cap = this._captureUs(mediaTime);
      const t0 = performance.timeOrigin + performance.now();
      const image = await frameToImage(frame, this.channels, this.scratch, this.init.codec.range === 'limited',
        (this.init.encoding && this.init.encoding.sample_bits) || 8);
      const grab = { mediaTime, timeHow, currentTime: v.currentTime, frameTime: ts };
      this.lastGrab = { ...grab, cap, buffered: v.buffered.length ? [v.buffered.start(0), v.buffered.end(v.buffered.length - 1)] : null };
      const meta = {
        grab, timeHow,
        index: cap.index !== undefined ? cap.index : Math.round(mediaTime * (this.init.fps || 30)),
        captureUs: cap.us, latencyHow: cap.how,
        decodedAt: performance.timeOrigin + performance.now(), grabbedAt: t0,
        receivedAt: performance.timeOrigin + performance.now(), source: 'hls', format: image.format,
      };
      if (!this.closed) this.sink(image, meta);
    } catch (e) {
      this.events.error(`HLS frame: ${e.message}`);
    } finally {
      if (frame) frame.close();
      this.busy = false;
    }
  }

  close() {
    this.closed = true;
    if (this.watchdog) clearInterval(this.watchdog);
    if (this.hls) this.hls.destroy();
    this.video.removeAttribute('src');
    try { this.video.load(); } catch (_) { /* ignore */ }
  }
}

/** Whether media time `t` (s) lies in one of the element's buffered ranges, `slack` s either side. */
export function inBuffered(ranges, t, slack) {
  if (!Number.isFinite(t) || !ranges) return false;
  for (let i = 0; i < ranges.length; i++) {
    if (t >= ranges.start(i) - slack && t <= ranges.end(i) + slack) return true;
  }
  return false;
}
