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
//
// Each test asks for the fixtures it needs (lib/harness.mjs: `server`, `browser`, `live`), so any
// one runs alone with `--only NAME`; the measuring and comparing is shared in lib/checks.mjs.
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { launch, openPage } from './lib/browser.mjs';
import { startServer, metrics } from './lib/server.mjs';
import { writePng } from './lib/files.mjs';
import { startReplay } from './lib/replay.mjs';
import { Suite } from './lib/harness.mjs';
import {
  assert, stats, waitFor, watch, steady, screenshotStats, assertPicture, rawMember, serverDecode,
  compareGeometry, checkFrame, hlsPlanesCompare,
} from './lib/checks.mjs';

const suite = new Suite();
const { bin: BIN, out: OUT, seconds: SECONDS } = suite;
const report = suite.report;
const test = (name, fn) => suite.test(name, fn);

test('lowlatency-steady', async (t) => {
  // (The `live` fixture has waited for three rendered frames and two seconds more.)
  const { page, server, init } = await t.use('live');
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

test('lowlatency-geometry-matches-server-decode', async (t) => {
  const { page, init, calibText, encodingText } = await t.use('live');
  const r = await checkFrame(BIN, page, init, calibText, encodingText, 'll');
  report.measurements.geometryLowLatency = r;
  return { note: `${r.bothValid} px valid in both, ${r.onlyGpu}+${r.onlyServer} disagree, max |Δ| ${r.maxErrMm.toExponential(2)} mm, 81 sampleXYZ pixels within ${r.sampledWorstMm.toExponential(2)} mm, texture ±${r.textureWorstDn}` };
});

test('screenshot-shows-object', async (t) => {
  const { page } = await t.use('live');
  await page.evaluate(() => { window.fringecast.setRender('texture'); window.fringecast.resetView(); });
  await page.waitForTimeout(1500);
  const s = await screenshotStats(page, path.join(OUT, 'lowlatency-texture.png'));
  assertPicture(s, 'texture view');
  report.measurements.screenshot = s;
  return { note: `${(100 * s.objectFraction).toFixed(0)} % object, luma std ${s.lumaStd.toFixed(1)}, ${s.colours} colours` };
});

test('render-rate', async (t) => {
  const { page } = await t.use('live');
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

test('render-modes-and-orbit', async (t) => {
  const { page } = await t.use('live');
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

test('hls', async (t) => {
  const { init } = await t.use('live');
  if (!init.hls) return { note: `skipped: the server offers no HLS for the ${init.codec.name} codec`, skipped: true };
  // The page leaves the low-latency channel: the test takes it (a later test gets a fresh one).
  const { page, server, calibText, encodingText } = await t.take('live');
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
  const ref = await serverDecode(BIN, writePng(f.width, f.height, f.channels, mine, `{"params":${encodingText}}`), calibText, 'hls');
  const r = await compareGeometry(page, ref, init.width, init.height, 0.05);
  report.measurements.geometryHls = r;
  await page.evaluate(() => window.fringecast.freeze(false));
  const s = await screenshotStats(page, path.join(OUT, 'hls-texture.png'));
  assertPicture(s, 'HLS view');
  return { note: `${w.renderedPerSecond.toFixed(1)} frames/s, latency p50 ${w.latencyP50Ms} ms (${w.latencyHow}), planes = ffmpeg's (frame offset ${planes.offsetFrames}), geometry max |Δ| ${r.maxErrMm.toExponential(2)} mm` };
});

test('layouts-and-pixel-formats', async (t) => {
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
  t.cleanup(() => b.close());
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
      const r = await checkFrame(BIN, p, pi, rawMember(it, 'calibration'), rawMember(it, 'encoding'), layout);
      out[key] = { ok: true, pixelFormat: st.pixelFormat, maxErrMm: r.maxErrMm, p999ErrMm: r.p999ErrMm, disagree: r.onlyGpu + r.onlyServer, textureWorstDn: r.textureWorstDn, planes: r.planesExact };
      notes.push(`${key}: ${st.pixelFormat}, max |Δ| ${r.maxErrMm.toExponential(1)} mm`);
    } finally {
      await srv.stop();
    }
  }
  report.measurements.layouts = out;
  const failed = Object.entries(out).filter(([, v]) => !v.ok);
  assert(failed.length === 0, `not decoded: ${JSON.stringify(failed)}`);
  return { note: notes.join('; ') };
});

test('codecs', async (t) => {
  // HEVC (Main, Main 10) and AV1 (8-, 10-bit) on the low-latency channel, each on its own small
  // server. What this Chromium reports it can decode (VideoDecoder.isConfigSupported) must
  // decode: the page's planes equal ffmpeg's decode of the same units (bit-exact) and the
  // rebuilt geometry matches the server's decode of that image. What it cannot decode must end
  // in the clear "cannot decode" message, naming the codec.
  const configs = [
    'av1:crf=30:zerolatency', 'av110:crf=30:zerolatency',
    'hevc:crf=20:preset=ultrafast:zerolatency', 'hevc10:crf=20:preset=ultrafast:zerolatency',
  ];
  const out = {};
  const notes = [];
  const b = await launch();
  t.cleanup(() => b.close());
  for (const video of configs) {
    const key = video.split(':')[0];
    const srv = await startServer({ bin: BIN, sources: ['sim:sphere'], loopFrames: 2, extra: ['--layout', 'luma_tiles', '--video', video] });
    try {
      const { page: p } = await openPage(b.ctx, `${srv.url}/?mode=lowlatency`);
      await p.waitForFunction(() => window.fringecast && window.fringecast.initText, null, { timeout: 60000, polling: 250 });
      const it = await p.evaluate(() => window.fringecast.initText);
      const pi = JSON.parse(it);
      assert(pi.codec.name === key.replace(/10$/, ''), `${key}: init names ${pi.codec.name}`);
      const bits = /10$/.test(key) ? 10 : 8;
      assert(pi.codec.bit_depth === bits, `${key}: init bit depth ${pi.codec.bit_depth}`);
      const cs = pi.codec.codec_string;
      assert(key.startsWith('av1') ? new RegExp(`^av01\\.0\\.\\d\\d[MH]\\.${bits === 10 ? '10' : '08'}$`).test(cs) : new RegExp(`^hvc1\\.${bits === 10 ? 2 : 1}\\.`).test(cs), `${key}: codec string ${cs}`);
      const supported = await p.evaluate(async (codec) => {
        try { return (await VideoDecoder.isConfigSupported({ codec, optimizeForLatency: true })).supported; } catch (_) { return false; }
      }, cs);
      await p.waitForFunction(() => window.fringecast.stats.framesRendered >= 3 || window.fringecast.stats.state === 'error' || window.fringecast.stats.errors > 0, null, { timeout: 120000, polling: 250 });
      const st = await stats(p);
      if (!supported) {
        const msg = await p.textContent('#message');
        out[key] = { supported, codecString: cs, message: msg, state: st.state };
        notes.push(`${key} (${cs}): not decodable here, message shown`);
        assert(st.state === 'error' && /cannot decode/.test(msg) && msg.includes(cs), `${key}: message ${JSON.stringify(msg)}`);
        continue;
      }
      assert(st.framesRendered >= 3, `${key}: ${cs} reported decodable but not decoded: ${st.lastError || st.message}`);
      assert(st.codec === pi.codec.name && st.codecString === cs && st.mode === 'lowlatency', `${key}: stats ${st.mode} ${st.codec} ${st.codecString}`);
      const r = await checkFrame(BIN, p, pi, rawMember(it, 'calibration'), rawMember(it, 'encoding'), key);
      out[key] = { supported, codecString: cs, pixelFormat: st.pixelFormat, maxErrMm: r.maxErrMm, p999ErrMm: r.p999ErrMm, disagree: r.onlyGpu + r.onlyServer, textureWorstDn: r.textureWorstDn, planes: r.planesExact };
      notes.push(`${key} (${cs}): ${st.pixelFormat}, planes = ffmpeg's, max |Δ| ${r.maxErrMm.toExponential(1)} mm`);
    } finally {
      await srv.stop();
    }
  }
  report.measurements.codecs = out;
  return { note: notes.join('; ') };
});

test('bayer-texture-replay', async (t) => {
  // The live pipeline sends grey texture; a Bayer-texture frame from `fringecast encode` of a
  // colour capture, replayed by a stand-in server, exercises the demosaicing shader.
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'fc-bayer-'));
  t.cleanup(() => fs.rmSync(dir, { recursive: true, force: true }));
  const b = await launch();
  t.cleanup(() => b.close());
  execFileSync(BIN, ['simulate', '--scene', 'bust', '--frames', '1', '--bayer', 'rggb', '--out', path.join(dir, 'cap')], { stdio: 'ignore' });
  execFileSync(BIN, ['encode', path.join(dir, 'cap'), '--codec', 'png', '--layout', 'luma_tiles', '--out', path.join(dir, 'enc')], { stdio: 'ignore' });
  const rp = await startReplay([path.join(dir, 'enc', 'frame_000000.png')]);
  t.cleanup(() => rp.stop());
  const pi = JSON.parse(rp.initText);
  assert(pi.encoding.texture.mode === 'bayer', `texture ${JSON.stringify(pi.encoding.texture)}`);
  const { page: p } = await openPage(b.ctx, `${rp.url}/?mode=lowlatency`);
  await waitFor(p, () => window.fringecast && window.fringecast.stats.framesRendered >= 2, null, 60000, 'replayed frames');
  const r = await checkFrame(BIN, p, pi, null, JSON.stringify(pi.encoding), 'bayer');
  await p.evaluate(() => { window.fringecast.setRender('texture'); window.fringecast.resetView(); });
  await p.waitForTimeout(1500);
  const s = await screenshotStats(p, path.join(OUT, 'bayer-texture.png'));
  assertPicture(s, 'Bayer texture view');
  report.measurements.bayer = { ...r, screenshot: s };
  return { note: `rggb demosaiced texture within ±${r.textureWorstDn} DN of fringecast decode; geometry max |Δ| ${r.maxErrMm.toExponential(1)} mm` };
});

test('message-without-webgl2', async (t) => {
  const server = await t.use('server');
  const b = await launch({ extraArgs: ['--disable-webgl', '--disable-3d-apis'] });
  t.cleanup(() => b.close());
  const { page: p } = await openPage(b.ctx, `${server.url}/`);
  await p.waitForFunction(() => window.fringecast && window.fringecast.stats.state === 'error', null, { timeout: 20000 });
  const msg = await p.textContent('#message');
  assert(/WebGL2/.test(msg), `message: ${msg}`);
  await p.screenshot({ path: path.join(OUT, 'no-webgl2.png') });
  return { note: msg.slice(0, 80) };
});

test('message-without-codec', async (t) => {
  const server = await t.use('server');
  const b = await launch();
  t.cleanup(() => b.close());
  const { page: p } = await openPage(b.ctx, `${server.url}/`, {
    init: () => { delete window.DecompressionStream; delete window.VideoDecoder; delete window.MediaSource; delete window.ManagedMediaSource; },
  });
  await p.waitForFunction(() => window.fringecast && window.fringecast.stats.message, null, { timeout: 60000 });
  await p.waitForTimeout(500);
  const msg = await p.textContent('#message');
  assert(/cannot decode|unavailable/i.test(msg), `message: ${msg}`);
  return { note: msg.slice(0, 100) };
});

// Last: it stops the main server (it takes it, so a test after it would get a fresh one).
test('reconnect-and-stream-list', async (t) => {
  const { ctx } = await t.use('browser');
  const server = await t.take('server');
  const { page } = await openPage(ctx, `${server.url}/?mode=auto`, { fresh: true });
  t.cleanup(() => page.close().catch(() => {}));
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
  const again = await startServer({ bin: BIN, listen: `127.0.0.1:${port}`, sources: ['sim:bust', 'sim:sphere'], loopFrames: 2 });
  t.cleanup(() => again.stop());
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

process.exit(await suite.run());
