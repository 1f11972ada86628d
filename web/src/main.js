// fringecast viewer: connects to a fringecast server, reads the init message (calibration and
// phase-encoding parameters), builds the per-pixel maps once, then decodes every frame of the 3D
// video (low-latency WebSocket channel or HLS) and rebuilds geometry and colour on the GPU.
//
// window.fringecast = { stats, sampleXYZ(x, y), ... } exposes the state to tests and users.

import Hls from 'hls.js';
import { Reconstructor } from './reconstruct.js';
import { View, RENDER_MODES } from './view.js';
import { HlsSource, lowLatencySupport, hlsSupport, nowUs } from './sources.js';
import { httpOnlyUrls, fetchInit } from './httponly.js';
import { isVideoCodec } from './unit.js';
import { countValid } from './layout.js';
import { decodePixelCpu } from './cpu.js';

const VERSION = '0.1.0';
// The worker bundle's URL, set by build.mjs.
/* global __FRINGECAST_WORKER__ */
const WORKER_URL = typeof __FRINGECAST_WORKER__ === 'string' ? __FRINGECAST_WORKER__ : './worker.js';
const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const token = params.get('token');

function withToken(path) {
  if (!token) return path;
  return path + (path.includes('?') ? '&' : '?') + 'token=' + encodeURIComponent(token);
}

function wsUrl(path) {
  const u = new URL(withToken(path), location.href);
  u.protocol = u.protocol === 'https:' ? 'wss:' : 'ws:';
  return u.href;
}

function b64(data) {
  // (10-bit samples are a Uint16Array: their little-endian bytes)
  const bytes = data instanceof Uint8Array ? data : new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  let s = '';
  for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  return btoa(s);
}

/** A sliding-window rate / mean. */
class Window {
  constructor(seconds) { this.s = seconds * 1000; this.items = []; }
  push(v, t = performance.now()) { this.items.push([t, v]); this._trim(t); }
  _trim(t) { while (this.items.length && this.items[0][0] < t - this.s) this.items.shift(); }
  sum(t = performance.now()) { this._trim(t); return this.items.reduce((a, b) => a + b[1], 0); }
  count(t = performance.now()) { this._trim(t); return this.items.length; }
  rate(t = performance.now()) { return this.sum(t) / (this.s / 1000); }
  values(t = performance.now()) { this._trim(t); return this.items.map((x) => x[1]); }
}

function percentile(vals, p) {
  if (!vals.length) return null;
  const s = [...vals].sort((a, b) => a - b);
  return s[Math.min(s.length - 1, Math.floor(p * (s.length - 1) + 0.5))];
}

const round1 = (v) => (v === null || v === undefined || !Number.isFinite(v) ? null : Math.round(v * 10) / 10);

class App {
  constructor() {
    this.stats = {
      version: VERSION,
      state: 'starting', message: '', mode: null, codec: null, stream: null, layout: null,
      framesReceived: 0, framesDecoded: 0, framesRendered: 0, framesSkipped: 0, framesDropped: 0,
      fps: 0, renderFps: 0, bitrateKbps: 0, latencyMs: null, latencyLastMs: null,
      latencyP50Ms: null, latencyP95Ms: null, latencyHow: null, latencyHowCounts: {}, timeHowCounts: {}, latencyParts: null, vertices: 0, gridVertices: 0,
      frameIndex: null, pixelFormat: null, width: 0, height: 0, errors: 0, lastError: null,
      reconnects: 0, mapsMs: null, renderer: null, connected: false, step: 1,
      // How frames reach the screen: 'websocket+webcodecs', 'websocket+png', 'hls.js+mse' or
      // 'native-hls' (the <video> element's own HLS, as on iOS Safari).
      path: null,
      // With an adaptive ladder (HLS): the renditions, and the one playing with its BANDWIDTH
      // (native HLS switches on its own and does not say).
      renditions: null, rendition: null, renditionBandwidth: null, renditionHistory: [],
      // hls.js's bandwidth estimate (bit/s) after the last fragment it loaded (null otherwise)
      bandwidthEstimate: null,
    };
    this.modePref = ['auto', 'lowlatency', 'hls'].includes(params.get('mode')) ? params.get('mode') : 'auto';
    this.renderMode = RENDER_MODES.includes(params.get('render')) ? params.get('render') : 'texture';
    // Grid step (every step-th camera pixel is a vertex); ?step=N fixes it, else "auto" adapts
    // it to the GPU time per frame.
    this.step = params.get('step') ? Math.max(1, parseInt(params.get('step'), 10) || 1) : 1;
    this.autoDetail = !params.get('step');
    this.lastDetailChange = 0;
    this.frozen = false;
    this.pending = null;
    this.current = null;
    this.worker = null;
    this.connectedTo = null;
    this.source = null;
    this.rec = null;
    this.recKey = null;
    this.init = null;
    this.streams = [];
    this.attempt = 0;
    this.win = {
      frames: new Window(1), renders: new Window(1), bytes: new Window(2), lat: new Window(1), latLong: new Window(10),
      parts: new Window(2),
    };
    this.awaitingDisplay = null;
  }

  // ---- messages ------------------------------------------------------------------------------
  say(text, level = 'info') {
    this.stats.message = text || '';
    const m = $('message');
    m.textContent = text || '';
    m.className = text ? `show ${level}` : '';
  }

  error(text) {
    this.stats.errors++;
    this.stats.lastError = text;
    console.warn('fringecast:', text);
  }

  // ---- start ---------------------------------------------------------------------------------
  start() {
    this.bindUi();
    const probe = document.createElement('canvas').getContext('webgl2');
    if (!probe) {
      this.stats.state = 'error';
      this.say('WebGL2 is not available in this browser (or it is switched off), so the 3D view cannot be built. Try a current Chrome, Edge, Firefox or Safari, and check that hardware acceleration or WebGL is enabled.', 'error');
      this.discover(false);
      return;
    }
    if (!probe.getExtension('EXT_color_buffer_float')) {
      this.stats.state = 'error';
      this.say('This GPU cannot render to float textures (WebGL2 EXT_color_buffer_float), which the 3D rebuild needs.', 'error');
      return;
    }
    try {
      this.view = new View($('view'));
    } catch (e) {
      this.stats.state = 'error';
      this.say(`Cannot create the WebGL2 view: ${e.message}`, 'error');
      return;
    }
    const dbg = this.view.gl.getExtension('WEBGL_debug_renderer_info');
    this.stats.renderer = dbg ? this.view.gl.getParameter(dbg.UNMASKED_RENDERER_WEBGL) : 'unknown';
    this.view.mode = this.renderMode;
    if (!params.get('step') && /swiftshader|llvmpipe|software/i.test(this.stats.renderer || '')) {
      // A software rasteriser: start at every fourth camera pixel (auto detail goes on from
      // there; at full detail such a renderer needs about a second per frame).
      this.setStep(4, this.autoDetail);
    }
    requestAnimationFrame((t) => this.loop(t));
    this.discover(true);
  }

  bindUi() {
    const mode = $('mode');
    mode.value = this.modePref;
    mode.addEventListener('change', () => this.setMode(mode.value));
    const render = $('render');
    for (const m of RENDER_MODES) render.add(new Option(m, m));
    render.value = this.renderMode;
    render.addEventListener('change', () => this.setRender(render.value));
    const detail = $('detail');
    detail.value = this.autoDetail ? '0' : String(this.step);
    detail.addEventListener('change', () => {
      const v = parseInt(detail.value, 10);
      this.autoDetail = v === 0;
      if (v > 0) this.setStep(v);
    });
    $('reset').addEventListener('click', () => this.view && this.view.resetView());
    $('stream').addEventListener('change', (e) => this.switchStream(e.target.value));
    window.addEventListener('keydown', (e) => {
      if (e.target && e.target.tagName === 'SELECT') return;
      if (e.key === 'r' || e.key === 'R') this.view && this.view.resetView();
    });
  }

  setMode(m) {
    this.modePref = m;
    $('mode').value = m;
    if (this.init && this.connectedTo) this.startSource(this.init);
  }

  setRender(m) {
    this.renderMode = m;
    $('render').value = m;
    if (this.view) this.view.setMode(m);
  }

  setStep(s, auto = false) {
    if (!auto && s > 0) this.autoDetail = false;
    this.step = s;
    this.stats.step = s;
    $('detail').value = this.autoDetail ? '0' : String(s);
    if (this.rec && this.init) {
      this.view.attach(this.rec, this.init, s, true);
      this.stats.gridVertices = this.view.vertexCount;
    }
  }

  // ---- connection ----------------------------------------------------------------------------
  async discover(connect) {
    const httpOnly = httpOnlyUrls(params, location.href);
    if (httpOnly) {
      // ?hls=URL: the playlist and the init message over HTTP, no WebSocket (httponly.js)
      if (!connect) return;
      this.modePref = 'hls';
      if (!this.worker) this.startWorker();
      try {
        const init = await fetchInit(httpOnly, token ? { Authorization: `Bearer ${token}` } : {});
        this.stats.stream = init.stream;
        this.connectedTo = init.stream;
        await this.onInit(init);
      } catch (e) {
        this.scheduleReconnect(`${e.message}.`);
      }
      return;
    }
    let list;
    try {
      const r = await fetch(withToken('/streams'), { cache: 'no-store' });
      if (r.status === 401) {
        this.stats.state = 'error';
        this.say('The server needs a token: open this page as /?token=TOKEN.', 'error');
        return;
      }
      if (!r.ok) throw new Error(`HTTP ${r.status}`);
      list = (await r.json()).streams || [];
    } catch (e) {
      if (connect) this.scheduleReconnect(`The server is not reachable (${e.message}).`);
      return;
    }
    this.streams = list;
    const sel = $('stream');
    sel.innerHTML = '';
    for (const s of list) {
      sel.add(new Option(`${s.id} — ${s.width}×${s.height} ${s.codec} ${s.layout}`, s.id));
    }
    $('stream-box').style.display = list.length > 1 ? '' : 'none';
    if (!list.length) {
      this.scheduleReconnect('The server has no streams.');
      return;
    }
    if (!connect) return;
    const want = this.stats.stream || params.get('stream');
    const pick = list.find((s) => s.id === want) || list[0];
    sel.value = pick.id;
    this.connect(pick);
  }

  switchStream(id) {
    const s = this.streams.find((x) => x.id === id);
    if (!s) return;
    const u = new URL(location.href);
    u.searchParams.set('stream', id);
    history.replaceState(null, '', u);
    this.closeConnection();
    this.stats.stream = id;
    this.connect(s);
  }

  closeConnection() {
    if (this.source) { this.source.close(); this.source = null; }
    if (this.worker) this.worker.postMessage({ type: 'close' });
    this.connectedTo = null;
    this.stats.connected = false;
  }

  startWorker() {
    const w = new Worker(WORKER_URL);
    w.onerror = (e) => this.error(`worker: ${e.message}`);
    w.onmessage = (ev) => {
      const m = ev.data;
      switch (m.type) {
        case 'init': this.initText = m.text; this.onInit(m.init); break;
        case 'frame': this.onImage(m.image, m.meta); break;
        case 'closed':
          this.closeConnection();
          this.scheduleReconnect(m.gotInit ? 'The connection to the server was lost.' : 'The server is not reachable.');
          break;
        case 'anchor': this.anchor = { index: m.index, captureUs: m.captureUs, at: performance.now() }; break;
        case 'dropped': this.stats.framesDropped += m.frames; break;
        case 'skipped': this.stats.framesSkipped += m.n; break;
        case 'received': this.stats.framesReceived += m.n; break;
        case 'bytes': this.win.bytes.push(m.n); break;
        case 'error': this.error(m.text); break;
        case 'gop': {
          const r = this.gopWaiters.get(m.id);
          if (r) { this.gopWaiters.delete(m.id); r(m.units); }
          break;
        }
        default: break;
      }
    };
    this.worker = w;
    this.gopWaiters = new Map();
    this.gopId = 0;
  }

  connect(s) {
    this.stats.state = 'connecting';
    this.stats.stream = s.id;
    if (this.attempt === 0) this.say(`Connecting to stream ${s.id}…`);
    if (!this.worker) this.startWorker();
    this.connectedTo = s.id;
    this.worker.postMessage({ type: 'connect', url: wsUrl(s.websocket || `/ws/${encodeURIComponent(s.id)}`) });
  }

  /** The H.264 units from the key frame before `index` up to it (worker history). */
  gop(index) {
    if (!this.worker) return Promise.resolve([]);
    const id = ++this.gopId;
    return new Promise((resolve) => {
      this.gopWaiters.set(id, resolve);
      this.worker.postMessage({ type: 'gop', id, index });
    });
  }

  scheduleReconnect(why) {
    this.attempt++;
    this.stats.reconnects++;
    this.stats.state = 'reconnecting';
    this.stats.connected = false;
    const base = Math.min(10, 0.5 * 2 ** Math.min(this.attempt - 1, 5));
    const delay = base * (0.8 + 0.4 * Math.random());
    this.say(`${why} Reconnecting in ${delay.toFixed(1)} s (attempt ${this.attempt})…`, 'warn');
    clearTimeout(this.retryTimer);
    this.retryTimer = setTimeout(() => this.discover(true), delay * 1000);
  }

  async onInit(init) {
    this.attempt = 0;
    this.init = init;
    this.stats.connected = true;
    this.stats.codec = init.codec && init.codec.name;
    this.stats.codecString = init.codec && init.codec.codec_string;
    this.stats.layout = init.encoding && init.encoding.layout;
    this.stats.width = init.width;
    this.stats.height = init.height;
    const key = JSON.stringify([init.encoding, init.calibration]);
    if (key !== this.recKey) {
      if (this.rec) { this.view.detach(); this.rec.dispose(); this.rec = null; }
      try {
        this.rec = new Reconstructor(this.view.renderer, init);
      } catch (e) {
        this.stats.state = 'error';
        this.say(`This stream cannot be rebuilt: ${e.message}`, 'error');
        this.closeConnection();
        return;
      }
      this.recKey = key;
      this.stats.mapsMs = round1(this.rec.mapsMs);
      this.view.attach(this.rec, init, this.step);
      this.stats.gridVertices = this.view.vertexCount;
      this.cpuCtx = { g: this.rec.geometry, maps: this.rec.maps, enc: init.encoding, calib: init.calibration };
    }
    $('hls-option').disabled = !init.hls;
    await this.startSource(init);
  }

  async startSource(init) {
    if (this.source) { this.source.close(); this.source = null; }
    const ll = await lowLatencySupport(init);
    const hs = hlsSupport(init, Hls);
    let mode = this.modePref;
    let note = '';
    if (mode === 'auto') {
      mode = ll.ok ? 'lowlatency' : hs.ok ? 'hls' : null;
      if (!ll.ok && hs.ok) note = `Low-latency channel unavailable (${ll.reason}); playing HLS.`;
    } else if (mode === 'lowlatency' && !ll.ok) {
      note = `Low-latency channel unavailable: ${ll.reason}.` + (hs.ok ? ' Playing HLS instead.' : '');
      mode = hs.ok ? 'hls' : null;
    } else if (mode === 'hls' && !hs.ok) {
      note = `HLS unavailable: ${hs.reason}.` + (ll.ok ? ' Using the low-latency channel instead.' : '');
      mode = ll.ok ? 'lowlatency' : null;
    }
    if (!mode) {
      this.stats.state = 'error';
      this.stats.mode = null;
      this.stats.path = null;
      this.say(`This browser cannot decode the stream: ${ll.reason}${init.hls ? `; ${hs.reason}` : ''}.`, 'error');
      return;
    }
    this.stats.mode = mode;
    this.stats.path = mode === 'lowlatency'
      ? (init.codec.name === 'png' ? 'websocket+png' : 'websocket+webcodecs')
      : (hs.native ? 'native-hls' : 'hls.js+mse');
    // how the HLS is packaged: 'ts', 'fmp4' or 'fmp4+ll' (Low-Latency parts)
    this.stats.hlsFormat = mode === 'hls' ? `${init.hls_format || 'ts'}${init.ll_hls ? '+ll' : ''}` : null;
    this.stats.renditions = mode === 'hls' && init.ladder ? init.ladder.map((r) => r.name) : null;
    this.stats.rendition = mode === 'hls' && init.ladder && hs.native ? 'native' : null;
    this.stats.renditionBandwidth = null;
    this.stats.state = 'live';
    this.say(note, note ? 'warn' : 'info');
    const channels = this.rec.geometry.channels;
    const events = {
      bytes: (n) => this.win.bytes.push(n),
      error: (t) => this.error(t),
      skipped: (n) => { this.stats.framesSkipped += n; },
      estimate: (bps) => { this.stats.bandwidthEstimate = Math.round(bps); },
      rendition: (r) => {
        this.stats.rendition = r.name;
        this.stats.renditionBandwidth = r.bandwidth || null;
        this.stats.renditionHistory = [...this.stats.renditionHistory, r.name].slice(-16);
      },
    };
    const sink = (image, meta) => this.onImage(image, meta);
    this.pending = null;
    if (mode === 'lowlatency') {
      this.worker.postMessage({ type: 'subscribe', channels });
      this.wanted = false;
      this.source = null;
    } else {
      this.worker.postMessage({ type: 'unsubscribe' });
      // The HLS clock: one low-latency unit header now and then (index ↔ capture time).
      this.anchor = null;
      this.worker.postMessage({ type: 'probe' });
      clearInterval(this.probeTimer);
      this.probeTimer = setInterval(() => { if (this.stats.mode === 'hls') this.worker.postMessage({ type: 'probe' }); }, 10000);
      this.source = new HlsSource(init, withToken(init.hls), $('hlsvideo'), sink, events, Hls, token, () => this.anchor,
        params.get('rendition'));
      this.source.start(channels, hs.native);
    }
  }

  onImage(image, meta) {
    if (meta.source === 'lowlatency') this.wanted = false;
    this.stats.framesDecoded++;
    if (this.pending) this.stats.framesSkipped++;
    this.pending = { image, meta };
  }

  // ---- frame loop ----------------------------------------------------------------------------
  loop(t) {
    requestAnimationFrame((tt) => this.loop(tt));
    const now = performance.now();
    if (!this.lastStats || now - this.lastStats > 250) {
      this.lastStats = now;
      this.updateStats(now);
    }
    const gl = this.view && this.view.gl;
    if (this.fence) {
      // At most one frame in flight on the GPU: a slow GPU then skips frames instead of queueing
      // them (which would add latency).
      if (gl.getSyncParameter(this.fence, gl.SYNC_STATUS) !== gl.SIGNALED) return;
      gl.deleteSync(this.fence);
      this.fence = null;
    }
    if (this.awaitingDisplay) {
      // The GPU has finished the frame; the compositor shows it with the next vsync.
      const m = this.awaitingDisplay;
      this.awaitingDisplay = null;
      if (m.captureUs > 0) {
        const t = nowUs() / 1000;
        const lat = t - m.captureUs / 1000;
        if (m.receivedAt && m.decodedAt && m.appliedAt) {
          // capture → received (server pipeline + network), → decoded (worker), → applied
          // (waiting for the GPU), → done on the GPU.
          this.win.parts.push([m.receivedAt - m.captureUs / 1000, m.decodedAt - m.receivedAt, m.appliedAt - m.decodedAt, t - m.appliedAt], now);
        }
        if (m.appliedAt) this.adaptDetail(t - m.appliedAt, now);
        this.stats.latencyLastMs = round1(lat);
        this.stats.latencyHow = m.latencyHow || 'capture-time';
        // (how many frames each way found its capture time: an HLS frame that is not mapped
        // by its PTS has an approximate clock and frame index)
        const counts = this.stats.latencyHowCounts;
        counts[this.stats.latencyHow] = (counts[this.stats.latencyHow] || 0) + 1;
        // (HLS: how each frame's media time was read, which its index follows)
        if (m.timeHow) this.stats.timeHowCounts[m.timeHow] = (this.stats.timeHowCounts[m.timeHow] || 0) + 1;
        this.win.lat.push(lat, now);
        this.win.latLong.push(lat, now);
      }
    }
    if (this.stats.mode === 'lowlatency' && !this.pending && !this.wanted && this.worker && !this.frozen) {
      // Ask the worker for its newest frame only now that the GPU is free, so that the frame
      // applied next is as fresh as possible.
      this.wanted = true;
      this.worker.postMessage({ type: 'want' });
    }
    let fresh = null;
    if (this.pending && !this.frozen && this.rec) {
      const { image, meta } = this.pending;
      this.pending = null;
      meta.appliedAt = nowUs() / 1000;
      try {
        this.rec.update(image);
        this.current = { meta, image };
        this.stats.frameIndex = meta.index;
        this.stats.pixelFormat = meta.format || 'png';
        this.stats.vertices = countValid(this.rec.geometry, image.data, this.init.encoding.sentinel.min_radius, image.bits || 8);
        this.view.dirty = true;
        fresh = meta;
      } catch (e) {
        this.error(e.message);
      }
    }
    if (this.view && this.view.dirty && this.rec) {
      this.view.render();
      this.stats.framesRendered++;
      this.win.renders.push(1, now);
      if (fresh) {
        this.win.frames.push(1, now);
        this.awaitingDisplay = fresh;
      }
      this.fence = gl.fenceSync(gl.SYNC_GPU_COMMANDS_COMPLETE, 0);
      gl.flush();
    }
  }

  /** Auto detail: a coarser grid (down to every 8th camera pixel) while the GPU needs over
   *  60 ms a frame — the display would lag the live stream — and a finer one under 15 ms. */
  adaptDetail(gpuMs, now) {
    if (!this.autoDetail) return;
    this.gpuTimes = this.gpuTimes || [];
    this.gpuTimes.push(gpuMs);
    if (this.gpuTimes.length < 6 || now - this.lastDetailChange < 3000) return;
    const avg = this.gpuTimes.reduce((a, b) => a + b, 0) / this.gpuTimes.length;
    this.gpuTimes = [];
    let s = this.step;
    if (avg > 60 && s < 8) s *= 2;
    else if (avg < 15 && s > 1) s /= 2;
    if (s !== this.step) {
      this.lastDetailChange = now;
      this.setStep(s, true);
    }
  }

  updateStats(now) {
    const s = this.stats;
    s.fps = round1(this.win.frames.count(now));
    s.renderFps = round1(this.win.renders.count(now));
    s.bitrateKbps = round1((this.win.bytes.rate(now) * 8) / 1000);
    const lv = this.win.lat.values(now);
    s.latencyMs = lv.length ? round1(lv.reduce((a, b) => a + b, 0) / lv.length) : null;
    const parts = this.win.parts.values(now);
    s.latencyParts = parts.length ? Object.fromEntries(['serverAndNetworkMs', 'decodeMs', 'waitMs', 'gpuMs'].map((k, i) => [k, round1(parts.reduce((a, p) => a + p[i], 0) / parts.length)])) : null;
    const ll = this.win.latLong.values(now);
    s.latencyP50Ms = round1(percentile(ll, 0.5));
    s.latencyP95Ms = round1(percentile(ll, 0.95));
    const how = { 'live-edge': ' (≈ live edge)', pts: ' (PTS)', 'program-date-time': ' (PDT)' }[s.latencyHow] || '';
    const lat = s.latencyMs === null ? '–' : `${s.latencyMs.toFixed(0)} ms${how}`;
    $('stats').textContent = [
      `${s.stream || '–'} · ${s.path || s.mode || '–'} · ${s.codec || '–'}${s.codecString ? ` ${s.codecString}` : ''}${s.pixelFormat && s.codec !== 'png' ? ` (${s.pixelFormat})` : ''} · ${s.layout || '–'}`,
      `3D fps ${s.fps.toFixed(1)}   render fps ${s.renderFps.toFixed(1)}`,
      `decoded ${s.framesDecoded}   skipped ${s.framesSkipped}   dropped ${s.framesDropped}`,
      `bitrate ${(s.bitrateKbps / 1000).toFixed(2)} Mbit/s${s.rendition ? `   rendition ${s.rendition} of ${(s.renditions || []).join(', ')}` : ''}`,
      `latency ${lat}`,
      `valid points ${s.vertices.toLocaleString('en')} of ${(s.width * s.height).toLocaleString('en')}, drawn grid ${s.gridVertices.toLocaleString('en')} vertices (step ${s.step}${this.autoDetail ? ', auto' : ''})`,
    ].join('\n');
  }

  profile(n) {
    if (!this.rec || !this.current) return null;
    const gl = this.view.gl;
    const rec = this.rec;
    const t = { empty: 0, sync: 0, upload: 0, decode: 0, geometry: 0, colour: 0, surface: 0, draw: 0, countValid: 0 };
    const f4 = new Float32Array(4), u4 = new Uint8Array(4);
    // readPixels of one pixel waits for the GPU (gl.finish does not, in Chromium).
    const sync = (rt) => {
      if (rt) this.view.renderer.readRenderTargetPixels(rt, 0, 0, 1, 1, rt.texture.type === 1009 ? u4 : f4);
      else { this.view.renderer.setRenderTarget(null); gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, u4); }
    };
    const img = this.current.image;
    for (let i = 0; i < n; i++) {
      let a = performance.now();
      this.view.world.visible = false;
      this.view.render(); sync(null);
      this.view.world.visible = true;
      t.empty += performance.now() - a;
      a = performance.now();
      sync(rec.rtA);
      t.sync += performance.now() - a;
      a = performance.now();
      rec.imgTex.image.data = img.data;
      rec.imgTex.needsUpdate = true;
      this.view.renderer.initTexture(rec.imgTex);
      sync(rec.rtA);
      let b = performance.now(); t.upload += b - a; a = b;
      rec._pass(rec.decodeMat, rec.rtA); sync(rec.rtA);
      b = performance.now(); t.decode += b - a; a = b;
      rec.geometryMat.uniforms.uStep.value = rec.step;
      rec._pass(rec.geometryMat, rec.rtGrid); sync(rec.rtGrid);
      b = performance.now(); t.geometry += b - a; a = b;
      if (rec.bayer) { rec._pass(rec.colourMat, rec.rtColour); sync(rec.rtColour); }
      b = performance.now(); t.colour += b - a; a = b;
      rec._pass(rec.surfaceMat, rec.rtSurf);
      this.view.copySurface();
      sync(rec.rtSurf);
      b = performance.now(); t.surface += b - a; a = b;
      this.view.render(); sync(null);
      b = performance.now(); t.draw += b - a; a = b;
      countValid(rec.geometry, img.data, this.init.encoding.sentinel.min_radius, img.bits || 8);
      b = performance.now(); t.countValid += b - a;
    }
    for (const k in t) t[k] = round1(t[k] / n);
    return t;
  }

  /**
   * Back-to-back frames for `ms` on the frame on screen, one per animation frame, each waited for
   * on the GPU (readPixels of one pixel): {rebuild: true} re-runs the whole per-frame GPU path
   * (upload, decode, geometry, surface, draw), else only the draw. Returns {fps, frames, step};
   * the animation-frame rate (the display's, 60 Hz headless) caps it.
   */
  async renderRate(ms = 3000, { rebuild = false } = {}) {
    if (!this.rec || !this.current) return null;
    const gl = this.view.gl;
    const u4 = new Uint8Array(4);
    const was = this.frozen;
    this.frozen = true;
    const t0 = performance.now();
    let n = 0;
    try {
      while (performance.now() - t0 < ms) {
        await new Promise((r) => requestAnimationFrame(r));
        if (rebuild) this.rec.update(this.current.image);
        this.view.render();
        this.view.renderer.setRenderTarget(null);
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, u4);
        n++;
      }
    } finally {
      this.frozen = was;
    }
    return { fps: round1(n / ((performance.now() - t0) / 1000)), frames: n, step: this.step };
  }

  // ---- API -----------------------------------------------------------------------------------
  sampleXYZ(x, y, opts = {}) {
    if (!this.rec || !this.current) return null;
    if (opts.cpu) {
      const r = decodePixelCpu(this.cpuCtx, this.current.image.data, Math.floor(x), Math.floor(y));
      return r.xyz;
    }
    return this.rec.sample(x, y);
  }
}

const app = new App();
window.fringecast = {
  version: VERSION,
  get stats() { return app.stats; },
  get init() { return app.init; },
  /** The init message exactly as received (floats as the server wrote them, e.g. −0.0). */
  get initText() { return app.initText; },
  /** Rebuilt XYZ (mm, camera frame, OpenCV axes) at camera pixel (x, y) of the frame on screen;
   * null where invalid. {cpu: true} runs the CPU decode of the same bytes instead of reading the
   * GPU result. */
  sampleXYZ: (x, y, opts) => app.sampleXYZ(x, y, opts),
  /** Many pixels at once: [[x, y], …] → [[X, Y, Z] | null, …]. */
  sampleMany: (pts, opts) => pts.map(([x, y]) => app.sampleXYZ(x, y, opts)),
  /** RGB of the rebuilt texture at camera pixel (x, y). */
  sampleColour: (x, y) => (app.rec && app.current ? app.rec.sampleColour(x, y) : null),
  /** Stop (true) or resume (false) applying new frames; decoding and stats go on. */
  freeze: (on = true) => { app.frozen = !!on; return app.current ? app.current.meta.index : null; },
  /** The frame on screen: {index, captureUs, width, height, channels, source, format}, and for
   * HLS `grab`: {mediaTime, timeHow, currentTime, frameTime} (how its index was found). */
  get frame() {
    if (!app.current) return null;
    const { meta, image } = app.current;
    return { index: meta.index, captureUs: meta.captureUs, width: image.width, height: image.height, channels: image.channels, source: meta.source, format: meta.format || 'png', ...(meta.grab ? { grab: meta.grab } : {}) };
  },
  /** The encoded-image bytes of the frame on screen, base64. */
  imageBase64: () => (app.current ? b64(app.current.image.data) : null),
  /** The last low-latency unit's payload (a PNG frame, or an H.264 access unit), base64. */
  unitBase64: () => {
    const m = app.current && app.current.meta;
    return m && m.unit ? { index: m.index, captureUs: m.captureUs, flags: m.flags, payload: b64(m.unit) } : null;
  },
  /** The H.264 access units from the last key frame up to the frame on screen (low-latency
   * channel), base64 each; resolves to [] for PNG or HLS. */
  gopBase64: async () => {
    const m = app.current && app.current.meta;
    if (!m || m.source !== 'lowlatency' || !isVideoCodec(app.init)) return [];
    const units = await app.gop(m.index);
    return units.map((u) => ({ index: u.index, key: u.key, data: b64(u.data) }));
  },
  /** The whole XYZ render target as base64 of Float32 (x, y, z, valid) per pixel. */
  xyzBase64: () => (app.rec && app.current ? b64(new Uint8Array(app.rec.readXYZ().buffer)) : null),
  /** Time the GPU work (ms, with gl.finish after each step) over `n` runs on the frame on screen. */
  profile: (n = 5) => app.profile(n),
  /** Sustained frames/s over `ms` ms: {rebuild: true} the whole per-frame GPU path, else the draw. */
  renderRate: (ms, opts) => app.renderRate(ms, opts),
  /** HLS timing internals (segments' first PTS and media times, the last grabbed frame). */
  hlsDebug: () => (app.source && app.source.frags ? { frags: [...app.source.frags.entries()], last: app.source.lastGrab, anchor: app.anchor } : null),
  setMode: (m) => app.setMode(m),
  setRender: (m) => app.setRender(m),
  /** Grid step 1, 2 or 4 (0: automatic). */
  setDetail: (s) => { if (s === 0) { app.autoDetail = true; $('detail').value = '0'; } else app.setStep(s); },
  resetView: () => app.view && app.view.resetView(),
  /** The viewing camera (View.cameraState): position, target, distance, azimuth, polar, fov. */
  get camera() { return app.view ? app.view.cameraState() : null; },
};
app.start();
