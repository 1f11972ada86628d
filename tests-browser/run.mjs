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
import { launchWebKit, webkitAvailable } from './lib/webkit.mjs';
import { startServer, startNginx, metrics } from './lib/server.mjs';
import { writePng } from './lib/files.mjs';
import { startReplay } from './lib/replay.mjs';
import { Suite } from './lib/harness.mjs';
import {
  assert, stats, waitFor, watch, steady, screenshotStats, assertPicture, rawMember, serverDecode,
  compareGeometry, checkFrame, hlsPlanesCompare, pictureStats,
} from './lib/checks.mjs';

const suite = new Suite();
const { bin: BIN, out: OUT, seconds: SECONDS } = suite;
const report = suite.report;
const test = (name, fn) => suite.test(name, fn);

/**
 * The server's playlist at `url` once it lists something (`want`, a pattern): the server
 * answers 503 "no segment yet" until its first segment (a GOP) is out, which on a loaded
 * machine can be seconds after the init message (60 s at most).
 */
async function playlistWhen(url, want) {
  let text = '';
  for (let i = 0; i < 120; i++) {
    const res = await fetch(url);
    text = await res.text();
    if (res.ok && want.test(text)) return text;
    await new Promise((r) => setTimeout(r, 500));
  }
  return text;
}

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
  const r = await hlsCheck(page, server, init, calibText, encodingText, 'hls');
  report.measurements.hls = r.measured;
  report.measurements.hlsPlanes = r.planes;
  report.measurements.geometryHls = r.geometry;
  return { note: r.note };
});

test('ll-hls', async (t) => {
  // Low-Latency HLS: a server with `--ll-hls` (fMP4 segments of 200 ms parts, blocking
  // playlist reload, preload hints); hls.js in the page loads the parts. The same checks as
  // the plain HLS test (planes = ffmpeg's decode of the fMP4 window, geometry = the server's
  // decode), and the latency is measured (not asserted) against the plain HLS test's.
  const srv = await startServer({ bin: BIN, loopFrames: 4, extra: ['--ll-hls'] });
  t.cleanup(() => srv.stop());
  const b = await launch();
  t.cleanup(() => b.close());
  const { page } = await openPage(b.ctx, `${srv.url}/?mode=hls`, { fresh: true });
  await waitFor(page, () => window.fringecast && window.fringecast.initText, null, 60000, 'the init message');
  const initText = await page.evaluate(() => window.fringecast.initText);
  const init = JSON.parse(initText);
  assert(init.hls_format === 'fmp4' && init.ll_hls && init.ll_hls.part_target === 0.2, `init: ${init.hls_format} ${JSON.stringify(init.ll_hls)}`);
  const list = await playlistWhen(new URL(init.hls, srv.url), /#EXT-X-PART:/);
  assert(/#EXT-X-PART:/.test(list) && /#EXT-X-PRELOAD-HINT/.test(list), `no parts in the playlist:\n${list}`);
  // (`allPts`: every frame of the watch found its index and capture time by its PTS. Until
  // 2026-12-25 the frames of a segment's later parts fell outside the media range the viewer
  // had noted from its first part and took the program-date-time fallback, whose frame index
  // is the media time's, not the stream's: 17 % of the frames here, and CI twice froze one of
  // them, 7 frames off the frame it showed.)
  const r = await hlsCheck(page, srv, init, rawMember(initText, 'calibration'), rawMember(initText, 'encoding'), 'll-hls', '/?mode=hls', { allPts: true });
  const st = await stats(page);
  assert(st.hlsFormat === 'fmp4+ll', `stats name ${st.hlsFormat}`);
  const m = await metrics(srv.url);
  const parts = Object.entries(m).find(([k]) => k.startsWith('fringecast_hls_requests_total') && k.includes('kind="part"'));
  assert(parts && Number(parts[1]) > 0, `hls.js fetched no parts: ${JSON.stringify(parts)}`);
  report.measurements.llHls = { ...r.measured, partRequests: Number(parts[1]) };
  report.measurements.geometryLlHls = r.geometry;
  return { note: `${r.note}; ${parts[1]} part requests` };
});

test('ladder', async (t) => {
  // An adaptive HLS ladder (`serve --ladder`): the master playlist lists the renditions (main,
  // high, cellular) with their measured rates; a page asked to stay on one (`?rendition=`)
  // plays it through hls.js and names it in its stats; its planes equal ffmpeg's decode of that
  // rendition's segments and the geometry matches the server's decode, with the one init message.
  const srv = await startServer({ bin: BIN, loopFrames: 4, extra: ['--ladder'] });
  t.cleanup(() => srv.stop());
  const b = await launch();
  t.cleanup(() => b.close());
  const pagePath = '/?mode=hls&rendition=cellular';
  const { page } = await openPage(b.ctx, `${srv.url}${pagePath}`, { fresh: true });
  await waitFor(page, () => window.fringecast && window.fringecast.initText, null, 60000, 'the init message');
  const initText = await page.evaluate(() => window.fringecast.initText);
  const init = JSON.parse(initText);
  const names = (init.ladder || []).map((r) => r.name).join(',');
  assert(names === 'main,high,cellular' && /\/master\.m3u8$/.test(init.hls), `init: ladder ${names}, hls ${init.hls}`);
  const master = await playlistWhen(new URL(init.hls, srv.url), /#EXT-X-STREAM-INF/);
  const rates = [...master.matchAll(/AVERAGE-BANDWIDTH=(\d+)/g)].map((m) => Number(m[1]));
  // high (CRF 6) > main (the default) > cellular
  assert(rates.length === 3 && rates[1] > rates[0] && rates[0] > rates[2], `master playlist rates ${rates}:\n${master}`);
  const cellular = init.ladder.find((r) => r.name === 'cellular');
  const r = await hlsCheck(page, srv, { ...init, hls: cellular.playlist }, rawMember(initText, 'calibration'), rawMember(initText, 'encoding'), 'ladder', pagePath);
  const st = await stats(page);
  assert(st.rendition === 'cellular' && (st.renditions || []).length === 3, `stats: rendition ${st.rendition} of ${JSON.stringify(st.renditions)}`);
  const m = await metrics(srv.url);
  const req = (name) => Number((Object.entries(m).find(([k]) => k.startsWith('fringecast_hls_rendition_requests_total') && k.includes(`rendition="${name}"`)) || [0, 0])[1]);
  assert(req('cellular') > 0, `no request for the cellular rendition: ${JSON.stringify(m)}`);
  // Switching by bandwidth: a page left to hls.js's choice climbs off `cellular` on loopback;
  // with its network throttled (Chromium's network emulation) to 1.2× the cellular rendition's
  // BANDWIDTH, which no other rendition fits, it goes down to `cellular`; freed, it leaves it.
  // hls.js times fragment loads on the page's main thread, so the pinned page is closed and
  // this one kept small: on a loaded machine a software-GPU draw of a large page outlasts a
  // fragment's load and hls.js would measure the draw (CI saw 1 s draws hold it on cellular).
  await page.close();
  const p2 = await b.ctx.newPage();
  await p2.setViewportSize({ width: 320, height: 240 });
  const cdp = await b.ctx.newCDPSession(p2);
  await cdp.send('Network.enable');
  const cap = async (bps) => cdp.send('Network.emulateNetworkConditions', { offline: false, latency: 0, downloadThroughput: bps, uploadThroughput: -1 });
  await p2.goto(`${srv.url}/?mode=hls`);
  const notOn = (s) => window.fringecast && window.fringecast.stats.rendition && window.fringecast.stats.rendition !== s;
  await waitFor(p2, notOn, 'cellular', 90000, 'hls.js on a rendition above cellular, on loopback');
  const now = await (await fetch(new URL(init.hls, srv.url))).text();
  const peak = Object.fromEntries([...now.matchAll(/:BANDWIDTH=(\d+)[^\n]*NAME="([^"]+)"/g)].map((x) => [x[2], Number(x[1])]));
  assert(peak.cellular > 0 && peak.main > 1.2 * peak.cellular, `master peaks ${JSON.stringify(peak)}`);
  await cap(Math.round((1.2 * peak.cellular) / 8));
  await waitFor(p2, (s) => window.fringecast.stats.rendition === s, 'cellular', 120000, `hls.js down to cellular at ${Math.round(1.2 * peak.cellular)} bit/s`);
  await cap(-1);
  try {
    await waitFor(p2, notOn, 'cellular', 120000, 'hls.js off cellular once the network is free');
  } catch (e) {
    const s2 = await stats(p2);
    throw new Error(`${e.message.split('; stats')[0]}: hls.js's estimate ${s2.bandwidthEstimate} bit/s (main's BANDWIDTH ${peak.main}), page draw ${s2.latencyParts && s2.latencyParts.gpuMs} ms, ${s2.renderFps} frames/s`);
  }
  const freed = await stats(p2);
  const history = freed.renditionHistory;
  await p2.close();
  report.measurements.ladder = { ...r.measured, masterAverageBandwidth: rates, requests: { main: req('main'), high: req('high'), cellular: req('cellular') }, switches: history, throttledTo: Math.round(1.2 * peak.cellular), estimateFreed: freed.bandwidthEstimate };
  report.measurements.geometryLadder = r.geometry;
  return { note: `${r.note}; rates (bit/s) main ${rates[0]}, high ${rates[1]}, cellular ${rates[2]}; switches ${history.join(' → ')} (estimate once freed ${freed.bandwidthEstimate} bit/s)` };
});

test('av1-hls', async (t) => {
  // AV1 over fMP4 HLS (an av01 track, docs/fmp4.md): 8-bit and 10-bit (pix=yuv420p10s, the
  // viewer's SAMPLE10 path), so both bit depths of av1C, each on its own small server; hls.js
  // on Chromium's MSE. The checks of `hls`: the frame on screen's planes equal ffmpeg's decode
  // of init + segments, the geometry matches `fringecast decode`; the stats name the codec and
  // the fMP4 path. (av110, 8-bit phase ×4 in 10-bit samples, differs from av110s only in the
  // viewer's reading of the samples, which `codecs` checks for both; it is not run here too,
  // to keep CI short.)
  const configs = ['av1:crf=30:zerolatency', 'av110:crf=30:zerolatency:pix=yuv420p10s'];
  const out = {};
  const notes = [];
  const b = await launch();
  t.cleanup(() => b.close());
  for (const video of configs) {
    const tenSamples = video.includes('pix=yuv420p10s');
    const key = video.split(':')[0] + (tenSamples ? 's' : '');
    const srv = await startServer({ bin: BIN, sources: ['sim:sphere'], loopFrames: 2, extra: ['--layout', 'luma_tiles', '--video', video] });
    try {
      const { page } = await openPage(b.ctx, `${srv.url}/?mode=hls`, { fresh: true });
      await waitFor(page, () => window.fringecast && window.fringecast.initText, null, 60000, 'the init message');
      const initText = await page.evaluate(() => window.fringecast.initText);
      const init = JSON.parse(initText);
      const cs = init.codec.codec_string;
      assert(init.codec.name === 'av1' && init.hls && init.hls_format === 'fmp4', `${key}: init ${init.codec.name} ${init.hls} ${init.hls_format}`);
      assert(new RegExp(`^av01\\.0\\.\\d\\d[MH]\\.${key === 'av1' ? '08' : '10'}$`).test(cs), `${key}: codec string ${cs}`);
      const mse = await page.evaluate((c) => MediaSource.isTypeSupported(`video/mp4; codecs="${c}"`), cs);
      assert(mse, `${key}: this Chromium's MSE refuses ${cs}`);
      const list = await playlistWhen(new URL(init.hls, srv.url), /#EXT-X-MAP:URI=/);
      const map = /#EXT-X-MAP:URI="([^"]+)"/.exec(list);
      assert(map, `${key}: no EXT-X-MAP:\n${list}`);
      const initSeg = Buffer.from(await (await fetch(new URL(map[1], new URL(init.hls, srv.url)))).arrayBuffer());
      assert(initSeg.includes(Buffer.from('av01')) && initSeg.includes(Buffer.from('av1C')), `${key}: the init segment has no av01/av1C`);
      const r = await hlsCheck(page, srv, init, rawMember(initText, 'calibration'), rawMember(initText, 'encoding'), `av1-hls-${key}`, '/?mode=hls', { anyOffset: true });
      assert(!r.planes.note, `${key}: planes not compared: ${r.planes.note}`);
      const st = await stats(page);
      assert(st.codec === 'av1' && st.codecString === cs && st.hlsFormat === 'fmp4' && st.mode === 'hls', `${key}: stats ${st.mode} ${st.path} ${st.codec} ${st.codecString} ${st.hlsFormat}`);
      out[key] = { ...r.measured, codecString: cs, pixFmt: r.planes.pixFmt, offsetFrames: r.planes.offsetFrames, maxErrMm: r.geometry.maxErrMm };
      notes.push(`${key} (${cs}, ${r.planes.pixFmt}): ${r.note}`);
    } finally {
      await srv.stop();
    }
  }
  report.measurements.av1Hls = out;
  return { note: notes.join('; ') };
});

test('hls-through-nginx', async (t) => {
  // A viewer pointed at a cache only: nginx (deploy/nginx/) in front of `serve`; the page is
  // nginx's, the playlist and the init message come through it over HTTP (`?hls=`), and the
  // page has no connection to fringecast. The checks of `hls`.
  const srv = await startServer({ bin: BIN, loopFrames: 4 });
  t.cleanup(() => srv.stop());
  const ngx = await startNginx(srv);
  if (!ngx) return { note: 'skipped: nginx is not installed (scripts/install-deps.sh installs nginx-light)', skipped: true };
  t.cleanup(() => ngx.stop());
  const initText = await (await fetch(`${ngx.url}/streams/bust/init.json`)).text();
  const init = JSON.parse(initText);
  const b = await launch();
  t.cleanup(() => b.close());
  const { page } = await openPage(b.ctx, 'about:blank', { fresh: true });
  const hosts = new Set();
  page.on('request', (r) => hosts.add(new URL(r.url()).host));
  const r = await hlsCheck(page, ngx, init, rawMember(initText, 'calibration'), rawMember(initText, 'encoding'), 'nginx',
    `/?hls=${encodeURIComponent(`${ngx.url}/hls/bust/index.m3u8`)}`);
  const origin = new URL(srv.url).host;
  assert(!hosts.has(origin), `the page reached the origin ${origin} directly: ${[...hosts].join(', ')}`);
  report.measurements.hlsThroughNginx = { ...r.measured, hosts: [...hosts] };
  return { note: `through nginx only (${[...hosts].join(', ')}): ${r.note}` };
});

/** A picture of the view: Playwright's clipped page screenshot, or WebKit's element screenshot. */
async function viewPicture(page, file) {
  if (page.locator) return screenshotStats(page, file);
  const png = await page.screenshot('#view');
  fs.writeFileSync(file, png);
  return pictureStats(png);
}

/**
 * The page (Chromium's or WebKit's) on HLS: steady frames; the frame on screen's planes equal
 * ffmpeg's decode of the server's segments at its PTS; its geometry matches `fringecast decode`;
 * the view shows the object.
 */
async function hlsCheck(page, server, init, calibText, encodingText, tag, pagePath = '/?mode=hls', opts = {}) {
  await page.goto(`${server.url}${pagePath}`);
  await waitFor(page, () => window.fringecast && window.fringecast.stats.mode === 'hls' && window.fringecast.stats.framesRendered >= 3, null, 90000, 'three HLS frames');
  await page.waitForTimeout(3000); // past hls.js's start-up (buffering, catching up to live)
  const w = await watch(page, SECONDS);
  const st = w.samples[w.samples.length - 1];
  const measured = {
    path: st.path, framesPerSecond: w.renderedPerSecond, decodedPerSecond: w.decodedPerSecond, latencyP50Ms: w.latencyP50Ms,
    latencyP95Ms: w.latencyP95Ms, latencyMeanMs: w.latencyMeanMs, latencyHow: w.latencyHow, latencyHowCounts: w.latencyHowCounts, timeHowCounts: w.timeHowCounts, latencyParts: w.latencyParts, bitrateKbps: w.bitrateKbps,
    pixelFormat: w.pixelFormat, perSecond: w.perSecond,
  };
  steady(w, `HLS (${tag})`);
  // (the element's clock is the last resort for a frame's media time, and a poor one:
  // WebKitGTK's moves in steps of seconds; both engines here give the frame's own time)
  assert(!w.timeHowCounts['element-clock'], `HLS (${tag}): frames timed by the element's clock, not their own: ${JSON.stringify(w.timeHowCounts)}`);
  if (opts.allPts) {
    const other = Object.keys(w.latencyHowCounts).filter((k) => k !== 'pts');
    assert(other.length === 0 && w.latencyHowCounts.pts > 0, `HLS (${tag}): frames not mapped by their PTS in ${SECONDS} s: ${JSON.stringify(w.latencyHowCounts)}`);
  }
  // The frame's planes against ffmpeg's decode of the same frame from the server's segments
  // (found by its PTS: this also checks the page's frame index and so its latency clock). A
  // page that lags so far that its frame has left the server's window by the time the window is
  // fetched is frozen again on a newer frame (at most three tries).
  let f, mine, planes;
  for (let attempt = 0; ; attempt++) {
    await page.evaluate(() => window.fringecast.freeze(true));
    await page.waitForTimeout(300);
    f = await page.evaluate(() => window.fringecast.frame);
    assert(f.source === 'hls', `frame source ${f.source}`);
    mine = Buffer.from(await page.evaluate(() => window.fringecast.imageBase64()), 'base64');
    planes = await hlsPlanesCompare(server.url, init, f, mine);
    const behind = /no frame near PTS (\d+) .* in the window (\d+)…/.exec(planes.reason || '');
    if (planes.equal || !behind || Number(behind[1]) >= Number(behind[2]) || attempt >= 2) break;
    await page.evaluate(() => window.fringecast.freeze(false));
    await page.waitForTimeout(1500);
  }
  // (`anyOffset`: the planes must equal some frame of the window bit for bit, wherever the
  // page's frame index puts it: under load the viewer's index has been seen one GOP off)
  const planesOk = planes.equal || (opts.anyOffset && planes.closestDiffering === 0);
  assert(planesOk, `HLS frame differs from ffmpeg's decode of the segment: ${JSON.stringify({ ...planes, pagePixelFormat: w.pixelFormat, index: f.index, grab: f.grab, timeHowCounts: w.timeHowCounts, latencyHowCounts: w.latencyHowCounts })}`);
  if (!planes.equal) planes.offsetFrames = planes.closestOffsetFrames;
  const ref = await serverDecode(BIN, writePng(f.width, f.height, f.channels, mine, `{"params":${encodingText}}`, init.encoding.sample_bits || 8), calibText, tag);
  const r = await compareGeometry(page, ref, init.width, init.height, 0.05);
  await page.evaluate(() => window.fringecast.freeze(false));
  const s = await viewPicture(page, path.join(OUT, `${tag}-texture.png`));
  assertPicture(s, `HLS view (${tag})`);
  return {
    measured, planes, geometry: r,
    note: `${st.path}: ${w.renderedPerSecond.toFixed(1)} frames/s, latency p50 ${w.latencyP50Ms} ms (${w.latencyHow}; frames ${JSON.stringify(w.latencyHowCounts)}, media time ${JSON.stringify(w.timeHowCounts)}), planes = ffmpeg's (frame offset ${planes.offsetFrames}), geometry max |Δ| ${r.maxErrMm.toExponential(2)} mm`,
  };
}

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
    'av1:crf=30:zerolatency', 'av110:crf=30:zerolatency', 'av110:crf=30:zerolatency:pix=yuv420p10s',
    'hevc:crf=20:preset=ultrafast:zerolatency', 'hevc10:crf=20:preset=ultrafast:zerolatency',
  ];
  const out = {};
  const notes = [];
  const b = await launch();
  t.cleanup(() => b.close());
  for (const video of configs) {
    // (`…s`: 10-bit samples, 10 bits of phase, pix=yuv420p10s)
    const tenSamples = video.includes('pix=yuv420p10s');
    const key = video.split(':')[0] + (tenSamples ? 's' : '');
    const srv = await startServer({ bin: BIN, sources: ['sim:sphere'], loopFrames: 2, extra: ['--layout', 'luma_tiles', '--video', video] });
    try {
      const { page: p } = await openPage(b.ctx, `${srv.url}/?mode=lowlatency`);
      await p.waitForFunction(() => window.fringecast && window.fringecast.initText, null, { timeout: 60000, polling: 250 });
      const it = await p.evaluate(() => window.fringecast.initText);
      const pi = JSON.parse(it);
      assert(pi.codec.name === key.replace(/10s?$/, ''), `${key}: init names ${pi.codec.name}`);
      const bits = /10s?$/.test(key) ? 10 : 8;
      assert(pi.codec.sample_bits === (tenSamples ? 10 : 8) && (pi.encoding.sample_bits || 8) === (tenSamples ? 10 : 8), `${key}: init sample bits ${pi.codec.sample_bits} / ${pi.encoding.sample_bits}`);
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

// ---- phones: touch and small screens (Chromium's mobile emulation) ---------------------------

/** The controls and the stats lie within the viewport, nothing scrolls sideways, the page is not zoomed. */
async function assertFits(page, what) {
  const f = await page.evaluate(() => {
    const W = window.innerWidth, H = window.innerHeight;
    const items = [];
    for (const el of document.querySelectorAll('#bar label, #bar select, #bar button, #stats')) {
      const r = el.getBoundingClientRect();
      if (getComputedStyle(el).display === 'none' || r.width === 0) continue;
      items.push({ el: el.id || el.tagName.toLowerCase(), left: r.left, right: r.right, top: r.top, bottom: r.bottom, h: r.height });
    }
    const bar = document.getElementById('bar').getBoundingClientRect();
    const st = document.getElementById('stats').getBoundingClientRect();
    return {
      W, H, scrollW: document.documentElement.scrollWidth, scrollH: document.documentElement.scrollHeight,
      scale: window.visualViewport ? window.visualViewport.scale : 1, barHeight: bar.height, barBottom: bar.bottom, statsTop: st.top, items,
    };
  });
  const out = f.items.filter((r) => r.left < -0.5 || r.top < -0.5 || r.right > f.W + 0.5 || r.bottom > f.H + 0.5);
  assert(out.length === 0, `${what}: outside the ${f.W}×${f.H} viewport: ${JSON.stringify(out)}`);
  assert(f.scrollW <= f.W && f.scrollH <= f.H, `${what}: the page scrolls (${f.scrollW}×${f.scrollH} in ${f.W}×${f.H})`);
  assert(Math.abs(f.scale - 1) < 1e-6, `${what}: zoomed to ${f.scale}`);
  assert(f.barHeight <= 0.3 * f.H, `${what}: the control bar takes ${f.barHeight} of ${f.H} px`);
  assert(f.statsTop >= f.barBottom, `${what}: the stats overlap the control bar`);
  const smallest = Math.min(...f.items.filter((r) => r.el === 'select' || r.el === 'reset').map((r) => r.h));
  return { viewport: `${f.W}×${f.H}`, barHeight: Math.round(f.barHeight), smallestControlPx: Math.round(smallest) };
}

const camera = (page) => page.evaluate(() => window.fringecast.camera);
const sub = (a, b) => a.map((v, i) => v - b[i]);
const dot = (a, b) => a.reduce((s, v, i) => s + v * b[i], 0);
const norm = (a) => Math.sqrt(dot(a, a));
const near = (a, b, tol) => Math.abs(a - b) <= tol;

/**
 * One-finger orbit, pinch zoom, two-finger pan and double-tap reset through `touch(type,
 * points)` (CDP Input.dispatchTouchEvent here); asserts the camera moved as OrbitControls' rules
 * say (rotation 2π per view height dragged, distance ÷ the pinch's spread ratio, the target
 * moved 2·d·tan(fov/2)/height per pixel panned), and that the double-tap returns to the start.
 */
async function touchGestures(page, touch, what) {
  const c0 = await camera(page);
  const h = c0.height, cx = Math.round(c0.width / 2), cy = Math.round(c0.height / 2);
  const drag = async (from, to, steps) => {
    await touch('touchStart', from);
    for (let k = 1; k <= steps; k++) await touch('touchMove', from.map((p, i) => ({ x: Math.round(p.x + ((to[i].x - p.x) * k) / steps), y: Math.round(p.y + ((to[i].y - p.y) * k) / steps) })));
    await touch('touchEnd', []);
  };
  const doubleTap = async () => {
    // Event times set by the test (so a loaded machine does not stretch the taps): down and up
    // 50 ms apart, the second tap 150 ms after the first.
    const t0 = Date.now() / 1000;
    for (let k = 0; k < 2; k++) {
      await touch('touchStart', [{ x: cx, y: cy }], t0 + 0.15 * k);
      await touch('touchEnd', [], t0 + 0.15 * k + 0.05);
    }
  };
  const atStart = async (why) => {
    const c = await camera(page);
    const d = Math.max(norm(sub(c.position, c0.position)), norm(sub(c.target, c0.target)));
    assert(d <= 1e-6 * c0.distance, `${what}: ${why}: the double-tap did not reset the camera (off by ${d} mm)`);
  };
  const res = {};
  // One finger: orbit.
  const dx = 80, dy = 30;
  await drag([{ x: cx, y: cy }], [{ x: cx + dx, y: cy + dy }], 8);
  let c = await camera(page);
  const wantAz = (-2 * Math.PI * dx) / h, wantPol = (-2 * Math.PI * dy) / h;
  res.orbit = { azimuth: c.azimuth - c0.azimuth, expectedAzimuth: wantAz, polar: c.polar - c0.polar, expectedPolar: wantPol };
  assert(near(c.azimuth - c0.azimuth, wantAz, 0.01 * Math.abs(wantAz) + 1e-3) && near(c.polar - c0.polar, wantPol, 0.01 * Math.abs(wantPol) + 1e-3), `${what}: orbit ${JSON.stringify(res.orbit)}`);
  assert(near(c.distance, c0.distance, 1e-6 * c0.distance), `${what}: orbit changed the distance`);
  await doubleTap();
  await atStart('after the orbit');
  // Two fingers spreading from 120 to 240 px apart: zoom in 2×.
  await drag([{ x: cx - 60, y: cy }, { x: cx + 60, y: cy }], [{ x: cx - 120, y: cy }, { x: cx + 120, y: cy }], 8);
  c = await camera(page);
  res.pinch = { distanceRatio: c.distance / c0.distance, expected: 0.5, targetMovedMm: norm(sub(c.target, c0.target)) };
  assert(near(res.pinch.distanceRatio, 0.5, 0.01), `${what}: pinch ${JSON.stringify(res.pinch)}`);
  assert(res.pinch.targetMovedMm <= 0.02 * c0.distance, `${what}: the pinch moved the target ${JSON.stringify(res.pinch)}`);
  assert(near(c.azimuth, c0.azimuth, 1e-3) && near(c.polar, c0.polar, 1e-3), `${what}: the pinch rotated the view`);
  await doubleTap();
  await atStart('after the pinch');
  // Two fingers moving together 60 px right: pan (the target and the camera move left in view).
  const px = 60;
  await drag([{ x: cx, y: cy - 60 }, { x: cx, y: cy + 60 }], [{ x: cx + px, y: cy - 60 }, { x: cx + px, y: cy + 60 }], 12);
  c = await camera(page);
  const moved = sub(c.target, c0.target);
  const wantMm = (2 * px * c0.distance * Math.tan((c0.fov * Math.PI) / 360)) / h;
  const want = c0.right.map((v) => -v * wantMm);
  res.pan = { targetMovedMm: norm(moved), expectedMm: wantMm, alongRight: dot(moved, c0.right), alongUp: dot(moved, c0.up), distanceRatio: c.distance / c0.distance };
  assert(norm(sub(moved, want)) <= 0.02 * wantMm, `${what}: pan ${JSON.stringify(res.pan)}`);
  assert(near(res.pan.distanceRatio, 1, 0.005) && near(c.azimuth, c0.azimuth, 1e-3), `${what}: the pan zoomed or rotated ${JSON.stringify(res.pan)}`);
  await doubleTap();
  await atStart('after the pan');
  return res;
}

test('phone-touch-and-small-screens', async (t) => {
  // A phone: 390×844 CSS px portrait, then 844×390 landscape, touch, mobile viewport, 2×
  // pixels, on the self-signed HTTPS/WSS server (the low-latency channel needs the secure
  // context that a phone on the LAN gets only over HTTPS).
  const server = await t.use('tlsServer');
  const b = await launch({ viewport: { width: 390, height: 844 }, context: { hasTouch: true, isMobile: true, deviceScaleFactor: 2, ignoreHTTPSErrors: true } });
  t.cleanup(() => b.close());
  const { page } = await openPage(b.ctx, `${server.url}/?mode=lowlatency`);
  await waitFor(page, () => window.fringecast && window.fringecast.stats.framesRendered >= 3, null, 120000, 'three frames over WSS on the phone');
  const secure = await page.evaluate(() => ({ protocol: location.protocol, secure: window.isSecureContext, path: window.fringecast.stats.path }));
  assert(secure.protocol === 'https:' && secure.secure, `not a secure context: ${JSON.stringify(secure)}`);
  assert(secure.path === 'websocket+webcodecs', `path ${secure.path}`);
  const cdp = await b.ctx.newCDPSession(page);
  const touch = (type, points, timestamp) => cdp.send('Input.dispatchTouchEvent', { type, touchPoints: points.map((p, i) => ({ x: p.x, y: p.y, id: i })), ...(timestamp ? { timestamp } : {}) });
  const out = { path: secure.path };
  for (const [w, h] of [[390, 844], [844, 390]]) {
    const key = w < h ? 'portrait' : 'landscape';
    await page.setViewportSize({ width: w, height: h });
    await page.waitForFunction(([ww, hh]) => window.innerWidth === ww && window.innerHeight === hh && window.fringecast.camera.height === hh, [w, h]);
    await page.evaluate(() => { window.fringecast.setRender('texture'); window.fringecast.resetView(); });
    const fit = await assertFits(page, key);
    const gestures = await touchGestures(page, touch, key);
    await page.waitForTimeout(1500);
    const s = await screenshotStats(page, path.join(OUT, `phone-${key}.png`));
    assertPicture(s, `phone ${key}`);
    out[key] = { fit, gestures, objectFraction: Number(s.objectFraction.toFixed(3)) };
  }
  const st = await stats(page);
  assert(st.errors === 0, `errors: ${st.lastError}`);
  report.measurements.phone = out;
  return { note: `https+wss ${out.path}; portrait ${out.portrait.fit.barHeight} px bar, landscape ${out.landscape.fit.barHeight} px; orbit Δazimuth ${out.portrait.gestures.orbit.azimuth.toFixed(4)} (want ${out.portrait.gestures.orbit.expectedAzimuth.toFixed(4)}), pinch ×${out.portrait.gestures.pinch.distanceRatio.toFixed(4)} (want 0.5), pan ${out.portrait.gestures.pan.targetMovedMm.toFixed(2)} mm (want ${out.portrait.gestures.pan.expectedMm.toFixed(2)})` };
});

// ---- WebKit (WebKitGTK's MiniBrowser through WebKitWebDriver) --------------------------------

/** What this WebKit offers the viewer: WebCodecs, MSE, native HLS, WebGL2. */
const FEATURES = async () => {
  const o = { userAgent: navigator.userAgent, secure: window.isSecureContext };
  o.VideoDecoder = typeof VideoDecoder === 'function';
  o.VideoFrame = typeof VideoFrame === 'function';
  o.MediaSource = typeof MediaSource === 'function';
  o.ManagedMediaSource = typeof ManagedMediaSource === 'function';
  o.DecompressionStream = typeof DecompressionStream === 'function';
  const v = document.createElement('video');
  o.nativeHls = v.canPlayType('application/vnd.apple.mpegurl') || 'no';
  o.mseH264 = o.MediaSource && MediaSource.isTypeSupported('video/mp4; codecs="avc1.64001f"');
  o.webcodecsH264 = o.VideoDecoder && (await VideoDecoder.isConfigSupported({ codec: 'avc1.64001f', optimizeForLatency: true }).then((r) => r.supported, () => false));
  const gl = document.createElement('canvas').getContext('webgl2');
  o.webgl2 = !!gl;
  o.pointerEvents = typeof PointerEvent === 'function';
  o.maxTouchPoints = navigator.maxTouchPoints;
  return o;
};

async function webkitFixture(t, server, { acceptInsecureCerts = false } = {}) {
  const wk = await launchWebKit({ acceptInsecureCerts });
  t.cleanup(() => wk.close());
  return wk;
}

test('webkit-lowlatency-tls', async (t) => {
  const why = webkitAvailable();
  if (why) return { note: `skipped: ${why}`, skipped: true };
  const server = await t.use('tlsServer');
  const { page } = await webkitFixture(t, server, { acceptInsecureCerts: true });
  await page.goto(`${server.url}/?mode=lowlatency`);
  const features = await page.evaluate(FEATURES);
  report.measurements.webkitFeatures = features;
  await waitFor(page, () => window.fringecast && (window.fringecast.stats.framesRendered >= 3 || window.fringecast.stats.state === 'error'), null, 120000, 'three frames in WebKit');
  const first = await stats(page);
  assert(first.framesRendered >= 3, `WebKit: ${first.message} (${first.lastError})`);
  await page.waitForTimeout(2000);
  const w = await watch(page, Math.min(SECONDS, 5));
  steady(w, 'WebKit low-latency channel');
  const st = w.samples[w.samples.length - 1];
  const init = await page.evaluate(() => window.fringecast.init);
  const initText = await page.evaluate(() => window.fringecast.initText);
  const r = await checkFrame(BIN, page, init, rawMember(initText, 'calibration'), rawMember(initText, 'encoding'), 'webkit');
  await page.evaluate(() => { window.fringecast.setRender('texture'); window.fringecast.resetView(); });
  await page.waitForTimeout(1500);
  const png = await page.screenshot('#view');
  fs.writeFileSync(path.join(OUT, 'webkit-texture.png'), png);
  const s = await pictureStats(png);
  assertPicture(s, 'WebKit texture view');
  report.measurements.webkitLowLatency = {
    path: st.path, codec: st.codec, pixelFormat: st.pixelFormat, renderer: st.renderer, framesPerSecond: w.renderedPerSecond,
    latencyP50Ms: w.latencyP50Ms, geometry: r, screenshot: s,
  };
  assert(st.path === 'websocket+webcodecs' || st.path === 'websocket+png', `path ${st.path}`);
  return { note: `${features.userAgent.match(/AppleWebKit\/\S+/)[0]}: https+wss ${st.path} (${st.codec} ${st.pixelFormat}), ${w.renderedPerSecond.toFixed(1)} frames/s, geometry max |Δ| ${r.maxErrMm.toExponential(1)} mm, planes = ffmpeg's; WebCodecs H.264 ${features.webcodecsH264}, MSE H.264 ${features.mseH264}, native HLS ${features.nativeHls}` };
});

/** A WebKit page on its own server started with `extra`, checked as the Chromium HLS tests are. */
async function webkitHlsCheck(t, extra, tag) {
  const srv = await startServer({ bin: BIN, loopFrames: 4, extra });
  t.cleanup(() => srv.stop());
  const { page } = await webkitFixture(t, srv);
  await page.goto(`${srv.url}/?mode=hls`);
  await waitFor(page, () => window.fringecast && window.fringecast.initText, null, 60000, 'the init message in WebKit');
  const initText = await page.evaluate(() => window.fringecast.initText);
  const init = JSON.parse(initText);
  const r = await hlsCheck(page, srv, init, rawMember(initText, 'calibration'), rawMember(initText, 'encoding'), tag);
  return { init, r, st: await stats(page) };
}

test('webkit-hls', async (t) => {
  // WebKit on HLS, as iOS Safari plays it: fMP4 segments (what Safari's own player and MSE
  // take without transmuxing) through hls.js on MSE, or the native player where MSE is
  // missing. The same checks as the Chromium HLS tests.
  const why = webkitAvailable();
  if (why) return { note: `skipped: ${why}`, skipped: true };
  const { r } = await webkitHlsCheck(t, ['--hls-format', 'fmp4'], 'webkit-hls');
  report.measurements.webkitHls = { ...r.measured, geometry: r.geometry };
  return { note: `WebKit ${r.note}` };
});

test('webkit-hevc-hls', async (t) => {
  // HEVC in fMP4 HLS (`hvc1`), which Safari plays, in WebKit: WebKitGTK's MSE decodes what its
  // GStreamer has (gstreamer1.0-libav's avdec_h265 here). The same checks as webkit-hls.
  const why = webkitAvailable();
  if (why) return { note: `skipped: ${why}`, skipped: true };
  const { init, r, st } = await webkitHlsCheck(t, ['--codec', 'hevc'], 'webkit-hevc-hls');
  assert(init.codec.name === 'hevc' && init.hls_format === 'fmp4' && /^hvc1\./.test(init.codec.codec_string), `init: ${JSON.stringify(init.codec)} ${init.hls_format}`);
  assert(st.codec === 'hevc' && st.hlsFormat === 'fmp4', `stats: ${st.codec} ${st.hlsFormat}`);
  report.measurements.webkitHevcHls = { ...r.measured, geometry: r.geometry, codecString: init.codec.codec_string };
  return { note: `WebKit, HEVC ${init.codec.codec_string}: ${r.note}` };
});

test('webkit-touch', async (t) => {
  // WebKitWebDriver (WebKitGTK 2.50) takes W3C pointer actions of pointerType "touch" but
  // delivers them as mouse pointer events (pointerType "mouse", one pointer id for every
  // finger, no touch events), so two-finger gestures (pinch, pan) cannot be driven in WebKit
  // here; "pen" actions do arrive as pen pointers. What can be driven is checked: a one-finger
  // drag orbits by 2π per view height dragged. (A double tap is not: the driver's action timing
  // cannot be set, and on a loaded machine its taps come slower than a double tap; the reset
  // button is checked instead.)
  const why = webkitAvailable();
  if (why) return { note: `skipped: ${why}`, skipped: true };
  const server = await t.use('server');
  const { page } = await webkitFixture(t, server);
  await page.goto(`${server.url}/?mode=lowlatency`);
  await waitFor(page, () => window.fringecast && window.fringecast.stats.framesRendered >= 2, null, 120000, 'frames in WebKit');
  await page.evaluate(() => {
    window.__pointers = [];
    document.getElementById('view').addEventListener('pointerdown', (e) => window.__pointers.push(e.pointerType));
  });
  const c0 = await camera(page);
  const x = Math.round(c0.width / 2), y = Math.round(c0.height / 2), dx = 90;
  const finger = (id, type, moves) => ({ type: 'pointer', id, parameters: { pointerType: type }, actions: moves });
  await page.actions([finger('f1', 'touch', [
    { type: 'pointerMove', x, y, origin: 'viewport' }, { type: 'pointerDown', button: 0 },
    { type: 'pointerMove', x: x + dx, y, duration: 200, origin: 'viewport' }, { type: 'pointerUp', button: 0 },
  ])]);
  const c1 = await camera(page);
  const types = await page.evaluate(() => window.__pointers);
  const want = (-2 * Math.PI * dx) / c0.height;
  assert(near(c1.azimuth - c0.azimuth, want, 0.01 * Math.abs(want) + 1e-3), `WebKit one-finger orbit: Δazimuth ${c1.azimuth - c0.azimuth}, want ${want} (pointers ${types})`);
  await page.evaluate(() => document.getElementById('reset').click());
  const c2 = await camera(page);
  const off = Math.max(norm(sub(c2.position, c0.position)), norm(sub(c2.target, c0.target)));
  assert(off <= 1e-6 * c0.distance, `WebKit reset: the camera is ${off} mm off the start`);
  report.measurements.webkitTouch = { pointerTypes: types, azimuth: c1.azimuth - c0.azimuth, expected: want };
  return { note: `one-finger "touch" action arrives as pointerType ${[...new Set(types)].join('/')}; orbit Δazimuth ${(c1.azimuth - c0.azimuth).toFixed(4)} (want ${want.toFixed(4)}); reset returns to the start; pinch, two-finger pan and timed double taps not drivable (one pointer for all fingers, no event times)` };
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
