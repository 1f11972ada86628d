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

/** Wall-clock now in µs since the Unix epoch (sub-millisecond). */
export function nowUs() {
  return (performance.timeOrigin + performance.now()) * 1000;
}

/** Can this browser decode the stream's codec on the low-latency channel? {ok, reason}. */
export async function lowLatencySupport(init) {
  const name = init.codec && init.codec.name;
  if (name === 'png') {
    return pngSupported() ? { ok: true }
      : { ok: false, reason: 'this browser has no DecompressionStream, needed to read the PNG frames' };
  }
  if (name === 'h264') {
    if (typeof VideoDecoder !== 'function') {
      return { ok: false, reason: 'this browser has no WebCodecs VideoDecoder (it needs a secure context: https or localhost)' };
    }
    const codec = init.codec.codec_string;
    try {
      const r = await VideoDecoder.isConfigSupported({ codec, optimizeForLatency: true });
      return r.supported ? { ok: true } : { ok: false, reason: `WebCodecs cannot decode ${codec}` };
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
  if (v.canPlayType('application/vnd.apple.mpegurl')) return { ok: true, native: true };
  return { ok: false, reason: `this browser cannot play HLS with ${codec} (no MSE support and no native HLS)` };
}

export class HlsSource {
  constructor(init, url, video, sink, events, Hls, token) {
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
        lowLatencyMode: true,
        liveSyncDurationCount: 1,
        liveMaxLatencyDurationCount: 4,
        maxLiveSyncPlaybackRate: 1.2,
        backBufferLength: 4,
        enableWorker: true,
        xhrSetup: token ? (xhr) => xhr.setRequestHeader('Authorization', `Bearer ${token}`) : undefined,
      });
      this.hls.on(this.Hls.Events.FRAG_LOADED, (_, d) => {
        const n = d.frag && d.frag.stats ? d.frag.stats.total || d.frag.stats.loaded : 0;
        if (n) this.events.bytes(n);
      });
      this.hls.on(this.Hls.Events.ERROR, (_, d) => {
        if (!d.fatal) return;
        this.events.error(`HLS: ${d.type} ${d.details}`);
        if (d.type === this.Hls.ErrorTypes.MEDIA_ERROR) this.hls.recoverMediaError();
        else if (!this.closed) setTimeout(() => { if (!this.closed) this.hls.startLoad(); }, 1000);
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
      v.requestVideoFrameCallback((now, md) => { this._grab(md); this._tick(); });
    } else {
      requestAnimationFrame(() => { this._grab(null); this._tick(); });
    }
  }

  /** Estimated capture time (µs) of the frame now shown, and how it was estimated. */
  _captureUs() {
    const h = this.hls;
    if (h && h.playingDate) return { us: h.playingDate.getTime() * 1000, how: 'program-date-time' };
    if (h && Number.isFinite(h.latency) && h.latency > 0) return { us: nowUs() - h.latency * 1e6, how: 'live-edge' };
    return { us: 0, how: 'unknown' };
  }

  async _grab(md) {
    const v = this.video;
    if (this.busy || v.readyState < 2 || !v.videoWidth) return;
    this.busy = true;
    let frame = null;
    try {
      const mediaTime = md ? md.mediaTime : v.currentTime;
      frame = new VideoFrame(v, { timestamp: Math.round(mediaTime * 1e6) });
      const cap = this._captureUs();
      const t0 = performance.timeOrigin + performance.now();
      const image = await frameToImage(frame, this.channels, this.scratch);
      const meta = {
        index: Math.round(mediaTime * (this.init.fps || 30)), captureUs: cap.us, latencyHow: cap.how,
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
    if (this.hls) this.hls.destroy();
    this.video.removeAttribute('src');
    try { this.video.load(); } catch (_) { /* ignore */ }
  }
}
