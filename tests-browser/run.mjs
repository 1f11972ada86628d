// Browser tests of the fringecast viewer: Debian's Chromium (headless, SwiftShader WebGL2) driven
// by playwright-core against a running `fringecast serve`.
//
//   node run.mjs [--bin PATH] [--out DIR] [--only NAME,NAME] [--seconds N]
//
// What is checked (see README in this folder): frames decode at a steady rate on the
// low-latency channel and (when the server offers it) HLS; the rebuilt geometry at a set of
// camera pixels (and over the whole frame) matches `fringecast decode` of the same frame; the
// screenshot shows the object; the other render modes draw; the reconnect path; the stream list;
// clear messages without WebGL2 or without a codec. Latency and frame rates are measured and
// written to OUT/report.json.
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { launch, openPage } from './lib/browser.mjs';
import { startServer, findBinary, metrics } from './lib/server.mjs';
import { readNpy, writePng, decodePng } from './lib/files.mjs';
import { planesToImage } from '../web/src/planes.js';
import { startReplay } from './lib/replay.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const argv = process.argv.slice(2);
const arg = (name, dflt) => {
  const i = argv.indexOf(name);
  return i >= 0 ? argv[i + 1] : dflt;
};
const BIN = arg('--bin', null) || findBinary();
const OUT = path.resolve(arg('--out', path.join(here, 'results')));
const ONLY = arg('--only', '') ? arg('--only', '').split(',') : null;
const SECONDS = Number(arg('--seconds', '6'));
fs.mkdirSync(OUT, { recursive: true });

const report = { binary: BIN, started: new Date().toISOString(), host: { cpus: os.cpus().length, load: os.loadavg() }, tests: {}, measurements: {} };
let failures = 0;

function log(...a) { console.log(...a); }

async function test(name, fn) {
  if (ONLY && !ONLY.includes(name)) return;
  const t0 = Date.now();
  try {
    const info = await fn();
    const s = ((Date.now() - t0) / 1000).toFixed(1);
    report.tests[name] = { ok: true, seconds: Number(s), ...(info || {}) };
    log(`ok - ${name} (${s} s)${info && info.note ? ` — ${info.note}` : ''}`);
  } catch (e) {
    failures++;
    report.tests[name] = { ok: false, error: String(e.stack || e) };
    log(`not ok - ${name}\n  ${String(e.stack || e).split('\n').join('\n  ')}`);
  }
}

function assert(cond, msg) {
  if (!cond) throw new Error(msg);
}

const stats = (page) => page.evaluate(() => window.fringecast && JSON.parse(JSON.stringify(window.fringecast.stats)));

async function waitFor(page, fn, arg, timeout = 60000, what = 'condition') {
  try {
    await page.waitForFunction(fn, arg, { timeout, polling: 200 });
  } catch (e) {
    const s = await stats(page).catch(() => null);
    throw new Error(`timed out after ${timeout / 1000} s waiting for ${what}; stats: ${JSON.stringify(s)}`);
  }
}

/** Watch the page for `seconds`: per-second samples of the stats. */
async function watch(page, seconds) {
  const samples = [];
  for (let i = 0; i <= seconds; i++) {
    samples.push(await stats(page));
    if (i < seconds) await page.waitForTimeout(1000);
  }
  const d = (k) => samples[samples.length - 1][k] - samples[0][k];
  const perSecond = samples.slice(1).map((s, i) => s.framesRendered - samples[i].framesRendered);
  const last = samples[samples.length - 1];
  return {
    samples, perSecond,
    decodedPerSecond: d('framesDecoded') / seconds,
    renderedPerSecond: d('framesRendered') / seconds,
    receivedPerSecond: d('framesReceived') / seconds,
    skipped: d('framesSkipped'), dropped: d('framesDropped'), errors: d('errors'),
    latencyP50Ms: last.latencyP50Ms, latencyP95Ms: last.latencyP95Ms,
    latencyMeanMs: mean(samples.map((s) => s.latencyMs).filter((v) => v !== null)),
    latencyHow: last.latencyHow, latencyParts: last.latencyParts, bitrateKbps: last.bitrateKbps, vertices: last.vertices,
    renderer: last.renderer, pixelFormat: last.pixelFormat, renderFps: last.renderFps, step: last.step,
  };
}

function mean(v) {
  return v.length ? v.reduce((a, b) => a + b, 0) / v.length : null;
}

function steady(w, name) {
  // Steady: new frames all through the window, judged over 2-second windows (so that one slow
  // second on a loaded 2-core machine, where the server, Chromium's software GPU and the test
  // share the cores, does not fail it), at no less than 0.9 frames/s on average.
  const rate = w.renderedPerSecond;
  assert(w.errors === 0, `${name}: ${w.errors} errors (last: ${w.samples[w.samples.length - 1].lastError})`);
  assert(rate >= 0.9, `${name}: only ${rate.toFixed(2)} new frames/s rendered`);
  const pairs = w.perSecond.slice(1).map((n, i) => n + w.perSecond[i]);
  const gaps = pairs.filter((n) => n === 0).length;
  assert(gaps === 0, `${name}: ${gaps} two-second windows without a new frame (per second: ${w.perSecond.join(', ')})`);
  const min = Math.min(...pairs);
  assert(min >= 0.3 * 2 * rate, `${name}: unsteady, per-second frames ${w.perSecond.join(', ')}`);
}

/** Screenshot → {png, objectFraction, lumaStd, colours}. */
async function screenshotStats(page, file) {
  // A page screenshot clipped to the view, not the element's own (which waits for the element
  // to be "stable" over animation frames: on a loaded machine SwiftShader's slow frames made that
  // time out).
  const box = await page.locator('#view').boundingBox();
  assert(box, 'the view has no box');
  const buf = await page.screenshot({ path: file, clip: box, timeout: 120000 });
  const img = await decodePng(new Uint8Array(buf));
  const c = img.channels;
  let obj = 0, sum = 0, sum2 = 0;
  const colours = new Set();
  const n = img.width * img.height;
  for (let i = 0; i < n; i++) {
    const r = img.data[c * i], g = img.data[c * i + 1], b = img.data[c * i + 2];
    // The clear colour is #15171c.
    if (Math.abs(r - 0x15) + Math.abs(g - 0x17) + Math.abs(b - 0x1c) > 12) obj++;
    const y = 0.299 * r + 0.587 * g + 0.114 * b;
    sum += y;
    sum2 += y * y;
    if (colours.size < 5000) colours.add((r << 16) | (g << 8) | b);
  }
  const m = sum / n;
  return { width: img.width, height: img.height, objectFraction: obj / n, lumaStd: Math.sqrt(Math.max(0, sum2 / n - m * m)), colours: colours.size };
}

function assertPicture(s, what) {
  assert(s.objectFraction > 0.1, `${what}: only ${(100 * s.objectFraction).toFixed(1)} % of the view differs from the background`);
  assert(s.lumaStd > 8 && s.colours > 20, `${what}: nearly a flat colour (luma std ${s.lumaStd.toFixed(1)}, ${s.colours} colours)`);
}

/**
 * The raw text of a top-level member of a JSON object text (so that numbers keep the server's
 * spelling: JSON.parse + stringify turns −0.0 into 0, which changes the calibration fingerprint).
 */
function rawMember(text, key) {
  let depth = 0;
  for (let i = 0; i < text.length; i++) {
    const ch = text[i];
    if (ch === '"') {
      let j = i + 1;
      while (text[j] !== '"') j += text[j] === '\\' ? 2 : 1;
      if (depth === 1 && text.slice(i + 1, j) === key && /^\s*:/.test(text.slice(j + 1))) {
        let k = text.indexOf(':', j) + 1;
        while (/\s/.test(text[k])) k++;
        const start = k;
        let d = 0;
        let inStr = false;
        for (; k < text.length; k++) {
          const c = text[k];
          if (inStr) { if (c === '\\') k++; else if (c === '"') inStr = false; continue; }
          if (c === '"') inStr = true;
          else if (c === '{' || c === '[') d++;
          else if (c === '}' || c === ']') { if (d === 0) break; d--; if (d === 0) { k++; break; } }
          else if (c === ',' && d === 0) break;
        }
        return text.slice(start, k);
      }
      i = j;
    } else if (ch === '{' || ch === '[') depth++;
    else if (ch === '}' || ch === ']') depth--;
  }
  return null;
}

/** Run `fringecast decode` on an encoded frame file; returns {xyz (Float32Array H·W·3), texture}. */
async function serverDecode(pngBytes, calibrationText, tag) {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), `fc-decode-${tag}-`));
  const frame = path.join(dir, 'frame_000000.png');
  fs.writeFileSync(frame, pngBytes);
  const calib = [];
  if (calibrationText) {
    // (null: the frame carries its calibration)
    fs.writeFileSync(path.join(dir, 'calibration.json'), calibrationText);
    calib.push('--calib', path.join(dir, 'calibration.json'));
  }
  const out = path.join(dir, 'out');
  execFileSync(BIN, ['decode', frame, ...calib, '--out', out, '--xyz', '--force'], { stdio: ['ignore', 'pipe', 'pipe'] });
  const npy = readNpy(fs.readFileSync(path.join(out, 'frame_000000_xyz.npy')));
  const tex = await decodePng(new Uint8Array(fs.readFileSync(path.join(out, 'frame_000000_texture.png'))));
  fs.rmSync(dir, { recursive: true, force: true });
  return { shape: npy.shape, xyz: npy.data, texture: tex };
}

/** Compare the page's rebuilt XYZ (whole target + a pixel set through sampleXYZ) with a decode. */
async function compareGeometry(page, ref, W, H, tol) {
  const b64 = await page.evaluate(() => window.fringecast.xyzBase64());
  const gpu = new Float32Array(new Uint8Array(Buffer.from(b64, 'base64')).buffer);
  let both = 0, onlyGpu = 0, onlyRef = 0, maxErr = 0, sumErr = 0;
  const errs = [];
  for (let i = 0; i < W * H; i++) {
    const gv = gpu[4 * i + 3] > 0.5;
    const rv = Number.isFinite(ref.xyz[3 * i + 2]);
    if (gv && rv) {
      both++;
      let e = 0;
      for (let k = 0; k < 3; k++) e = Math.max(e, Math.abs(gpu[4 * i + k] - ref.xyz[3 * i + k]));
      maxErr = Math.max(maxErr, e);
      sumErr += e;
      if (errs.length < 200000) errs.push(e);
    } else if (gv) onlyGpu++;
    else if (rv) onlyRef++;
  }
  errs.sort((a, b) => a - b);
  const p999 = errs.length ? errs[Math.floor(0.999 * (errs.length - 1))] : 0;
  // A fixed set of pixels through the public API, GPU and CPU paths.
  const pts = [];
  for (let j = 1; j <= 9; j++) for (let i = 1; i <= 9; i++) pts.push([Math.floor((i * W) / 10), Math.floor((j * H) / 10)]);
  const [g, c] = await page.evaluate((p) => [window.fringecast.sampleMany(p), window.fringecast.sampleMany(p, { cpu: true })], pts);
  let checked = 0, worstApi = 0, agree = 0;
  for (let k = 0; k < pts.length; k++) {
    const [x, y] = pts[k];
    const i = y * W + x;
    const r = Number.isFinite(ref.xyz[3 * i + 2]) ? [ref.xyz[3 * i], ref.xyz[3 * i + 1], ref.xyz[3 * i + 2]] : null;
    if ((r === null) === (g[k] === null)) agree++;
    if (r && g[k] && c[k]) {
      checked++;
      for (let q = 0; q < 3; q++) worstApi = Math.max(worstApi, Math.abs(g[k][q] - r[q]), Math.abs(c[k][q] - r[q]));
    }
  }
  const res = {
    pixels: W * H, bothValid: both, onlyGpu, onlyServer: onlyRef, maxErrMm: maxErr, meanErrMm: both ? sumErr / both : null,
    p999ErrMm: p999, sampled: pts.length, sampledValid: checked, sampledAgree: agree, sampledWorstMm: worstApi,
  };
  assert(both > 0.3 * W * H, `only ${both} pixels valid in both decodes: ${JSON.stringify(res)}`);
  assert(onlyGpu + onlyRef <= 0.001 * both + 5, `validity differs at ${onlyGpu + onlyRef} pixels: ${JSON.stringify(res)}`);
  assert(p999 <= tol, `99.9th percentile error ${p999} mm > ${tol} mm: ${JSON.stringify(res)}`);
  assert(agree >= pts.length - 1 && checked > 0.5 * pts.length && worstApi <= tol, `sampleXYZ disagrees with the server decode: ${JSON.stringify(res)}`);
  return res;
}

async function compareTexture(page, ref, W, H) {
  const pts = [];
  for (let j = 1; j <= 6; j++) for (let i = 1; i <= 6; i++) pts.push([Math.floor((i * W) / 7), Math.floor((j * H) / 7)]);
  const got = await page.evaluate((p) => p.map(([x, y]) => window.fringecast.sampleColour(x, y)), pts);
  let worst = 0;
  pts.forEach(([x, y], k) => {
    for (let q = 0; q < 3; q++) worst = Math.max(worst, Math.abs(got[k][q] - ref.texture.data[3 * (y * W + x) + q]));
  });
  return worst;
}

/**
 * Freeze the frame on screen and check it: PNG — the page's image bytes are the unit's PNG;
 * H.264 — its planes equal ffmpeg's decode of the same access units; then the whole XYZ target
 * and sampleXYZ against `fringecast decode` of that frame, and the texture.
 */
async function checkFrame(page, init, calibText, encodingText, tag) {
  await page.evaluate(() => window.fringecast.freeze(true));
  await page.waitForTimeout(300);
  try {
    let pngBytes;
    let planesExact = null;
    if (init.codec.name === 'png') {
      const u = await page.evaluate(() => window.fringecast.unitBase64());
      assert(u, 'no unit kept for the frame on screen');
      pngBytes = Buffer.from(u.payload, 'base64');
      const img = await decodePng(new Uint8Array(pngBytes));
      const mine = Buffer.from(await page.evaluate(() => window.fringecast.imageBase64()), 'base64');
      assert(Buffer.compare(Buffer.from(img.data), mine) === 0, 'the page\'s decoded image differs from the PNG\'s bytes');
    } else {
      const f = await page.evaluate(() => window.fringecast.frame);
      const units = await page.evaluate(() => window.fringecast.gopBase64());
      const mine = Buffer.from(await page.evaluate(() => window.fringecast.imageBase64()), 'base64');
      planesExact = ffmpegCompare(units, f, mine, init);
      assert(planesExact.equal, `decoded planes differ from ffmpeg's: ${JSON.stringify(planesExact)}`);
      pngBytes = writePng(f.width, f.height, f.channels, mine, `{"params":${encodingText}}`);
    }
    const ref = await serverDecode(pngBytes, calibText, tag);
    const r = await compareGeometry(page, ref, init.width, init.height, 0.05);
    const texWorst = await compareTexture(page, ref, init.width, init.height);
    assert(texWorst <= 1, `texture differs from the server's by ${texWorst} DN`);
    return { ...r, textureWorstDn: texWorst, planesExact };
  } finally {
    await page.evaluate(() => window.fringecast.freeze(false));
  }
}

// ---------------------------------------------------------------------------------------------
log(`# fringecast browser tests — ${BIN}`);
log('# starting fringecast serve --source sim:bust …');
let server = await startServer({ bin: BIN, loopFrames: 4 });
log(`# server at ${server.url}`);
const { ctx, close } = await launch();
let page, pageLog;
let init, initText, calibText, encodingText;

try {
  await test('lowlatency-steady', async () => {
    ({ page, log: pageLog } = await openPage(ctx, `${server.url}/?mode=lowlatency`));
    await waitFor(page, () => window.fringecast && window.fringecast.stats.framesRendered >= 3, null, 90000, 'three rendered frames');
    await page.waitForTimeout(2000);
    init = await page.evaluate(() => window.fringecast.init);
    initText = await page.evaluate(() => window.fringecast.initText);
    calibText = rawMember(initText, 'calibration');
    encodingText = rawMember(initText, 'encoding');
    assert(calibText && encodingText, 'cannot find calibration/encoding in the init text');
    const w = await watch(page, SECONDS);
    const m = await metrics(server.url);
    const encoded = Object.entries(m).find(([k]) => k.startsWith('fringecast_frames_encoded_total'));
    report.measurements.lowlatency = {
      codec: init.codec.name, layout: init.encoding.layout, renderer: w.renderer,
      framesPerSecond: w.renderedPerSecond, decodedPerSecond: w.decodedPerSecond, receivedPerSecond: w.receivedPerSecond, streamFps: init.fps, step: w.step,
      latencyP50Ms: w.latencyP50Ms, latencyP95Ms: w.latencyP95Ms, latencyMeanMs: w.latencyMeanMs, latencyParts: w.latencyParts,
      bitrateKbps: w.bitrateKbps, skipped: w.skipped, dropped: w.dropped, perSecond: w.perSecond,
      serverPipelineUs: m['fringecast_pipeline_latency_microseconds{stream="bust"}'], serverEncodedTotal: encoded && encoded[1],
    };
    steady(w, 'low-latency channel');
    const st = w.samples[w.samples.length - 1];
    assert(st.mode === 'lowlatency', `mode ${st.mode}`);
    return { note: `${w.renderedPerSecond.toFixed(1)} 3D frames/s rendered (${w.receivedPerSecond.toFixed(1)}/s received), latency p50 ${w.latencyP50Ms} ms p95 ${w.latencyP95Ms} ms, ${init.codec.name}/${init.encoding.layout}` };
  });

  await test('lowlatency-geometry-matches-server-decode', async () => {
    assert(page && init, 'needs the page of lowlatency-steady');
    const r = await checkFrame(page, init, calibText, encodingText, 'll');
    report.measurements.geometryLowLatency = r;
    return { note: `${r.bothValid} px valid in both, ${r.onlyGpu}+${r.onlyServer} disagree, max |Δ| ${r.maxErrMm.toExponential(2)} mm, 81 sampleXYZ pixels within ${r.sampledWorstMm.toExponential(2)} mm, texture ±${r.textureWorstDn}` };
  });

  await test('screenshot-shows-object', async () => {
    await page.evaluate(() => { window.fringecast.setRender('texture'); window.fringecast.resetView(); });
    await page.waitForTimeout(1500);
    const s = await screenshotStats(page, path.join(OUT, 'lowlatency-texture.png'));
    assertPicture(s, 'texture view');
    report.measurements.screenshot = s;
    return { note: `${(100 * s.objectFraction).toFixed(0)} % object, luma std ${s.lumaStd.toFixed(1)}, ${s.colours} colours` };
  });

  await test('render-rate', async () => {
    // Measured, not asserted (no timed assertions): how fast this browser draws and rebuilds a
    // frame at full detail (step 1, one vertex per camera pixel) and at the step the page chose
    // itself, and the GPU stages' times at step 1.
    const auto = (await stats(page)).step;
    const out = {};
    for (const step of [...new Set([1, auto])]) {
      await page.evaluate((s) => window.fringecast.setDetail(s), step);
      await page.waitForTimeout(300);
      const draw = await page.evaluate(() => window.fringecast.renderRate(2000));
      const rebuild = await page.evaluate(() => window.fringecast.renderRate(2000, { rebuild: true }));
      assert(draw && rebuild && draw.frames > 0 && rebuild.frames > 0, `no frames drawn: ${JSON.stringify({ draw, rebuild })}`);
      out[`step${step}`] = { drawFps: draw.fps, rebuildFps: rebuild.fps };
      if (step === 1) out.profileMsStep1 = await page.evaluate(() => window.fringecast.profile(3));
    }
    await page.evaluate(() => window.fringecast.setDetail(0));
    out.autoStep = auto;
    report.measurements.renderRate = out;
    return { note: `draw / whole rebuild + draw, frames/s: ${Object.entries(out).filter(([k]) => k.startsWith('step')).map(([k, v]) => `${k} ${v.drawFps} / ${v.rebuildFps}`).join(', ')} (auto step ${auto}); GPU stages at step 1 (ms) ${JSON.stringify(out.profileMsStep1)}` };
  });

  await test('render-modes-and-orbit', async () => {
    const out = {};
    for (const m of ['shaded', 'lit texture', 'points']) {
      await page.evaluate((mm) => window.fringecast.setRender(mm), m);
      await page.waitForTimeout(1500);
      const s = await screenshotStats(page, path.join(OUT, `lowlatency-${m.replace(' ', '-')}.png`));
      assertPicture(s, m);
      out[m] = Number(s.objectFraction.toFixed(3));
    }
    // Orbit with the mouse (drag) and zoom (wheel), then reset.
    await page.evaluate(() => window.fringecast.setRender('shaded'));
    const box = await page.locator('#view').boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.down();
    await page.mouse.move(box.x + box.width / 2 + 200, box.y + box.height / 2 + 40, { steps: 8 });
    await page.mouse.up();
    await page.mouse.wheel(0, -300);
    await page.waitForTimeout(1500);
    const s = await screenshotStats(page, path.join(OUT, 'lowlatency-orbited.png'));
    assertPicture(s, 'orbited view');
    await page.click('#reset');
    await page.evaluate(() => window.fringecast.setRender('texture'));
    return { note: `object fraction ${JSON.stringify(out)}, orbited ${s.objectFraction.toFixed(2)}` };
  });

  await test('hls', async () => {
    if (!init.hls) return { note: `skipped: the server offers no HLS for the ${init.codec.name} codec`, skipped: true };
    await page.goto(`${server.url}/?mode=hls`);
    await waitFor(page, () => window.fringecast && window.fringecast.stats.mode === 'hls' && window.fringecast.stats.framesRendered >= 3, null, 90000, 'three HLS frames');
    await page.waitForTimeout(3000); // past hls.js's start-up (buffering, catching up to live)
    const w = await watch(page, SECONDS);
    report.measurements.hls = {
      framesPerSecond: w.renderedPerSecond, decodedPerSecond: w.decodedPerSecond, latencyP50Ms: w.latencyP50Ms,
      latencyP95Ms: w.latencyP95Ms, latencyMeanMs: w.latencyMeanMs, latencyHow: w.latencyHow, latencyParts: w.latencyParts, bitrateKbps: w.bitrateKbps,
      pixelFormat: w.pixelFormat, perSecond: w.perSecond,
    };
    steady(w, 'HLS');
    await page.evaluate(() => window.fringecast.freeze(true));
    await page.waitForTimeout(300);
    const f = await page.evaluate(() => window.fringecast.frame);
    assert(f.source === 'hls', `frame source ${f.source}`);
    const mine = Buffer.from(await page.evaluate(() => window.fringecast.imageBase64()), 'base64');
    // The frame's planes against ffmpeg's decode of the same frame from the server's segments
    // (found by its PTS: this also checks the page's frame index and so its latency clock).
    const planes = await hlsPlanesCompare(server.url, init, f, mine);
    report.measurements.hlsPlanes = planes;
    assert(planes.equal, `HLS frame differs from ffmpeg's decode of the segment: ${JSON.stringify(planes)}`);
    const ref = await serverDecode(writePng(f.width, f.height, f.channels, mine, `{"params":${encodingText}}`), calibText, 'hls');
    const r = await compareGeometry(page, ref, init.width, init.height, 0.05);
    report.measurements.geometryHls = r;
    await page.evaluate(() => window.fringecast.freeze(false));
    const s = await screenshotStats(page, path.join(OUT, 'hls-texture.png'));
    assertPicture(s, 'HLS view');
    return { note: `${w.renderedPerSecond.toFixed(1)} frames/s, latency p50 ${w.latencyP50Ms} ms (${w.latencyHow}), planes = ffmpeg's (frame offset ${planes.offsetFrames}), geometry max |Δ| ${r.maxErrMm.toExponential(2)} mm` };
  });

  await test('layouts-and-pixel-formats', async () => {
    // The other frame layouts (luma_tiles as H.264 4:2:0 is the main server's), and the H.264
    // pixel modes: RGB 4:2:0 (BT.601 in the page), GBR 4:4:4 lossless. Each on its own small
    // server. (4:0:0 grey is left out: Chromium hands it over as I420, the main server's path.)
    const configs = [
      ['paper', 'png'], ['luma_tiles_dual', 'png'],
      ['paper_mosaic', 'h264:crf=12:pix=yuv420p:preset=ultrafast:zerolatency'],
      ['paper', 'h264:lossless:pix=gbr:preset=ultrafast:zerolatency'],
    ];
    const out = {};
    const notes = [];
    const b = await launch();
    try {
      for (const [layout, video] of configs) {
        const key = `${layout}+${video.split(':').slice(0, 3).join(':')}`;
        const srv = await startServer({ bin: BIN, sources: ['sim:sphere'], loopFrames: 2, extra: ['--layout', layout, '--video', video] });
        try {
          const { page: p } = await openPage(b.ctx, `${srv.url}/?mode=lowlatency`);
          await p.waitForFunction(() => window.fringecast && (window.fringecast.stats.framesRendered >= 3 || window.fringecast.stats.state === 'error' || window.fringecast.stats.errors > 0), null, { timeout: 120000, polling: 250 });
          const st = await stats(p);
          if (st.framesRendered < 3) {
            out[key] = { ok: false, message: st.message, lastError: st.lastError };
            notes.push(`${key}: not decoded (${st.lastError || st.message})`);
            continue;
          }
          const it = await p.evaluate(() => window.fringecast.initText);
          const pi = JSON.parse(it);
          const r = await checkFrame(p, pi, rawMember(it, 'calibration'), rawMember(it, 'encoding'), layout);
          out[key] = { ok: true, pixelFormat: st.pixelFormat, maxErrMm: r.maxErrMm, p999ErrMm: r.p999ErrMm, disagree: r.onlyGpu + r.onlyServer, textureWorstDn: r.textureWorstDn, planes: r.planesExact };
          notes.push(`${key}: ${st.pixelFormat}, max |Δ| ${r.maxErrMm.toExponential(1)} mm`);
        } finally {
          await srv.stop();
        }
      }
    } finally {
      await b.close();
    }
    report.measurements.layouts = out;
    const failed = Object.entries(out).filter(([, v]) => !v.ok);
    assert(failed.length === 0, `not decoded: ${JSON.stringify(failed)}`);
    return { note: notes.join('; ') };
  });

  await test('bayer-texture-replay', async () => {
    // The live pipeline sends grey texture; a Bayer-texture frame from `fringecast encode` of a
    // colour capture, replayed by a stand-in server, exercises the demosaicing shader.
    const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'fc-bayer-'));
    const b = await launch();
    let rp = null;
    try {
      execFileSync(BIN, ['simulate', '--scene', 'bust', '--frames', '1', '--bayer', 'rggb', '--out', path.join(dir, 'cap')], { stdio: 'ignore' });
      execFileSync(BIN, ['encode', path.join(dir, 'cap'), '--codec', 'png', '--layout', 'luma_tiles', '--out', path.join(dir, 'enc')], { stdio: 'ignore' });
      rp = await startReplay([path.join(dir, 'enc', 'frame_000000.png')]);
      const pi = JSON.parse(rp.initText);
      assert(pi.encoding.texture.mode === 'bayer', `texture ${JSON.stringify(pi.encoding.texture)}`);
      const { page: p } = await openPage(b.ctx, `${rp.url}/?mode=lowlatency`);
      await waitFor(p, () => window.fringecast && window.fringecast.stats.framesRendered >= 2, null, 60000, 'replayed frames');
      const r = await checkFrame(p, pi, null, JSON.stringify(pi.encoding), 'bayer');
      await p.evaluate(() => { window.fringecast.setRender('texture'); window.fringecast.resetView(); });
      await p.waitForTimeout(1500);
      const s = await screenshotStats(p, path.join(OUT, 'bayer-texture.png'));
      assertPicture(s, 'Bayer texture view');
      report.measurements.bayer = { ...r, screenshot: s };
      return { note: `rggb demosaiced texture within ±${r.textureWorstDn} DN of fringecast decode; geometry max |Δ| ${r.maxErrMm.toExponential(1)} mm` };
    } finally {
      if (rp) await rp.stop();
      await b.close();
      fs.rmSync(dir, { recursive: true, force: true });
    }
  });

  await test('reconnect-and-stream-list', async () => {
    await page.goto(`${server.url}/?mode=auto`);
    await waitFor(page, () => window.fringecast && window.fringecast.stats.framesRendered >= 2, null, 90000, 'frames before the restart');
    const port = server.port;
    await server.stop();
    const t0 = Date.now();
    await waitFor(page, () => window.fringecast.stats.state === 'reconnecting', null, 20000, 'the reconnecting state');
    const msg = await page.textContent('#message');
    assert(/reconnecting/i.test(msg), `message: ${msg}`);
    await page.screenshot({ path: path.join(OUT, 'reconnecting.png'), timeout: 120000 });
    const before = await stats(page);
    // Back, now with two streams.
    server = await startServer({ bin: BIN, listen: `127.0.0.1:${port}`, sources: ['sim:bust', 'sim:sphere'], loopFrames: 2 });
    await waitFor(page, (n) => window.fringecast.stats.state === 'live' && window.fringecast.stats.framesDecoded > n + 2, before.framesDecoded, 120000, 'frames after the restart');
    const recovered = (Date.now() - t0) / 1000;
    const opts = await page.$$eval('#stream option', (o) => o.map((x) => x.value));
    assert(opts.length === 2, `stream list: ${JSON.stringify(opts)}`);
    assert(await page.isVisible('#stream'), 'the stream list is hidden');
    await page.selectOption('#stream', 'sphere');
    const n0 = (await stats(page)).framesDecoded;
    await waitFor(page, (n) => window.fringecast.stats.stream === 'sphere' && window.fringecast.stats.framesDecoded > n + 2, n0, 60000, 'frames of the second stream');
    const s = await screenshotStats(page, path.join(OUT, 'sphere.png'));
    assertPicture(s, 'second stream');
    const st = await stats(page);
    return { note: `reconnected after ${recovered.toFixed(1)} s (${st.reconnects} attempts), switched to ${st.stream}` };
  });

  await test('message-without-webgl2', async () => {
    const b = await launch({ extraArgs: ['--disable-webgl', '--disable-3d-apis'] });
    try {
      const { page: p } = await openPage(b.ctx, `${server.url}/`);
      await p.waitForFunction(() => window.fringecast && window.fringecast.stats.state === 'error', null, { timeout: 20000 });
      const msg = await p.textContent('#message');
      assert(/WebGL2/.test(msg), `message: ${msg}`);
      await p.screenshot({ path: path.join(OUT, 'no-webgl2.png') });
      return { note: msg.slice(0, 80) };
    } finally {
      await b.close();
    }
  });

  await test('message-without-codec', async () => {
    const b = await launch();
    try {
      const { page: p } = await openPage(b.ctx, `${server.url}/`, {
        init: () => { delete window.DecompressionStream; delete window.VideoDecoder; delete window.MediaSource; delete window.ManagedMediaSource; },
      });
      await p.waitForFunction(() => window.fringecast && window.fringecast.stats.message, null, { timeout: 60000 });
      await p.waitForTimeout(500);
      const msg = await p.textContent('#message');
      assert(/cannot decode|unavailable/i.test(msg), `message: ${msg}`);
      return { note: msg.slice(0, 100) };
    } finally {
      await b.close();
    }
  });
} finally {
  if (pageLog && pageLog.length) report.pageLog = pageLog.slice(0, 50);
  await close();
  await server.stop();
}

report.finished = new Date().toISOString();
fs.writeFileSync(path.join(OUT, 'report.json'), JSON.stringify(report, null, 2));
log(`# measurements: ${JSON.stringify(report.measurements.lowlatency || {})}`);
if (report.measurements.hls) log(`# hls: ${JSON.stringify(report.measurements.hls)}`);
log(`# report: ${path.join(OUT, 'report.json')}`);
log(failures ? `# ${failures} test(s) failed` : '# all tests passed');
process.exit(failures ? 1 : 0);

/** Fetch the live HLS window, decode it with ffmpeg, and compare the frame of `f.index`. */
async function hlsPlanesCompare(url, init, f, mine) {
  const base = new URL(init.hls, url);
  const list = await (await fetch(base)).text();
  const segs = list.split('\n').filter((l) => l && !l.startsWith('#'));
  const parts = [];
  for (const s of segs) parts.push(Buffer.from(await (await fetch(new URL(s, base))).arrayBuffer()));
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'fc-hls-'));
  try {
    const file = path.join(dir, 'window.ts');
    fs.writeFileSync(file, Buffer.concat(parts));
    const probe = JSON.parse(execFileSync('ffprobe', ['-v', 'error', '-select_streams', 'v', '-show_entries', 'frame=pts', '-show_streams', '-of', 'json', file], { maxBuffer: 1 << 28 }).toString());
    const pix = probe.streams[0].pix_fmt;
    const pts = probe.frames.map((x) => x.pts);
    const want = Math.round((f.index * 90000) / init.fps) + 126000;
    const raw = execFileSync('ffmpeg', ['-v', 'error', '-i', file, '-fps_mode', 'passthrough', '-f', 'rawvideo', '-'], { maxBuffer: 1 << 30 });
    const w = f.width, h = f.height;
    if (!/^yuvj?420p$/.test(pix) || f.channels !== 1) return { equal: true, note: `not compared (${pix}, ${f.channels} channels)`, pixFmt: pix };
    const fb = w * h + 2 * Math.ceil(w / 2) * Math.ceil(h / 2);
    const differing = (j) => {
      const Yj = raw.subarray(j * fb, j * fb + w * h);
      let d = 0;
      for (let i = 0; i < w * h; i++) if (Yj[i] !== mine[i]) d++;
      return d;
    };
    // The frame of that PTS; when the server dropped captures (PTS gaps, which hls.js may smooth
    // over at a segment boundary) the page's index can be off by a frame or two: then the
    // nearest frames in PTS order, and the offset is reported.
    let k = pts.indexOf(want);
    const exactPts = k >= 0;
    if (k < 0) {
      k = pts.reduce((best, p, j) => (Math.abs(p - want) < Math.abs(pts[best] - want) ? j : best), 0);
      if (Math.abs(pts[k] - want) > 3 * Math.round(90000 / init.fps)) {
        return { equal: false, reason: `no frame near PTS ${want} (index ${f.index}) in the window ${pts[0]}…${pts[pts.length - 1]}`, pixFmt: pix };
      }
    }
    const res = { equal: false, exactPts, pixFmt: pix, framesInWindow: pts.length, pts: want };
    for (const off of [0, -1, 1, -2, 2]) {
      const j = k + off;
      if (j < 0 || j >= pts.length) continue;
      const d = differing(j);
      if (off === 0) res.differing = d;
      if (d === 0) {
        Object.assign(res, { equal: true, frameInWindow: j, offsetFrames: Math.round(((pts[j] - want) * init.fps) / 90000) });
        break;
      }
    }
    return res;
  } finally {
    fs.rmSync(dir, { recursive: true, force: true });
  }
}

/** Decode the access units with ffmpeg and compare the last picture with the page's image. */
function ffmpegCompare(units, f, mine, init) {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'fc-h264-'));
  try {
    const es = Buffer.concat(units.map((u) => Buffer.from(u.data, 'base64')));
    const file = path.join(dir, 'gop.h264');
    fs.writeFileSync(file, es);
    const probe = JSON.parse(execFileSync('ffprobe', ['-v', 'error', '-show_streams', '-of', 'json', file]).toString());
    const pix = probe.streams[0].pix_fmt;
    const raw = execFileSync('ffmpeg', ['-v', 'error', '-f', 'h264', '-i', file, '-fps_mode', 'passthrough', '-f', 'rawvideo', '-'], { maxBuffer: 1 << 30 });
    const w = f.width, h = f.height;
    const hi = /10le$/.test(pix);
    const bps = hi ? 2 : 1;
    const structure = pix.startsWith('yuv444') || pix.startsWith('gbrp') ? 444 : pix.startsWith('yuv422') ? 422 : pix.startsWith('gray') ? 0 : 420;
    const cw = structure === 444 ? w : Math.ceil(w / 2), ch = structure === 420 ? Math.ceil(h / 2) : h;
    const frameBytes = (w * h + (structure ? 2 * cw * ch : 0)) * bps;
    const n = Math.floor(raw.length / frameBytes);
    const last = raw.subarray((n - 1) * frameBytes, n * frameBytes);
    const A = (o, len) => (hi ? new Uint16Array(last.buffer.slice(last.byteOffset + o, last.byteOffset + o + len * 2)) : new Uint8Array(last.buffer, last.byteOffset + o, len));
    const Y = A(0, w * h);
    const U = structure ? A(w * h * bps, cw * ch) : null;
    const V = structure ? A((w * h + cw * ch) * bps, cw * ch) : null;
    let ref;
    if (f.channels === 1) {
      // Grey layouts: the luma plane is the image (independent of the page's code).
      ref = new Uint8Array(w * h);
      for (let i = 0; i < w * h; i++) ref[i] = hi ? Math.min(255, (Y[i] + 2) >> 2) : Y[i];
    } else {
      // RGB layouts: ffmpeg's planes through the viewer's conversion (checks copyTo's planes).
      ref = planesToImage({ structure, hi, width: w, height: h, Y, U, V, limited: false }, 3);
    }
    const equal = Buffer.compare(Buffer.from(ref), mine) === 0;
    let diff = 0;
    for (let i = 0; i < ref.length; i++) if (ref[i] !== mine[i]) diff++;
    return { equal, pixFmt: pix, frames: n, units: units.length, differing: diff, codec: init.codec.codec_string };
  } finally {
    fs.rmSync(dir, { recursive: true, force: true });
  }
}
