// What the browser tests measure and compare, shared by every test: the page's stats, steady
// frame rates, screenshots, and the frame on screen against `fringecast decode` and ffmpeg.
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { readNpy, writePng, decodePng } from './files.mjs';
import { planesToImage } from '../../web/src/planes.js';

export function assert(cond, msg) {
  if (!cond) throw new Error(msg);
}

export const stats = (page) => page.evaluate(() => window.fringecast && JSON.parse(JSON.stringify(window.fringecast.stats)));

export async function waitFor(page, fn, arg, timeout = 60000, what = 'condition') {
  try {
    await page.waitForFunction(fn, arg, { timeout, polling: 200 });
  } catch (e) {
    const s = await stats(page).catch(() => null);
    throw new Error(`timed out after ${timeout / 1000} s waiting for ${what}; stats: ${JSON.stringify(s)}`);
  }
}

/** Watch the page for `seconds`: per-second samples of the stats. */
export async function watch(page, seconds) {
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
    latencyHow: last.latencyHow, latencyHowCounts: countsDelta(samples[0].latencyHowCounts, last.latencyHowCounts), timeHowCounts: countsDelta(samples[0].timeHowCounts, last.timeHowCounts), latencyParts: last.latencyParts, bitrateKbps: last.bitrateKbps, vertices: last.vertices,
    renderer: last.renderer, pixelFormat: last.pixelFormat, renderFps: last.renderFps, step: last.step,
  };
}

/** Per key, how much a count of `b` rose over `a` (the keys that rose). */
function countsDelta(a = {}, b = {}) {
  const out = {};
  for (const [k, v] of Object.entries(b || {})) if (v - ((a || {})[k] || 0) > 0) out[k] = v - ((a || {})[k] || 0);
  return out;
}

export function mean(v) {
  return v.length ? v.reduce((a, b) => a + b, 0) / v.length : null;
}

export function steady(w, name) {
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

/** Screenshot of the view → {width, height, objectFraction, lumaStd, colours}. */
export async function screenshotStats(page, file) {
  // A page screenshot clipped to the view, not the element's own (which waits for the element
  // to be "stable" over animation frames: on a loaded machine SwiftShader's slow frames made that
  // time out).
  const box = await page.locator('#view').boundingBox();
  assert(box, 'the view has no box');
  const buf = await page.screenshot({ path: file, clip: box, timeout: 120000 });
  return pictureStats(buf);
}

/** Statistics of a PNG picture of the view: the fraction that is not the background, etc. */
export async function pictureStats(buf) {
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

export function assertPicture(s, what) {
  assert(s.objectFraction > 0.1, `${what}: only ${(100 * s.objectFraction).toFixed(1)} % of the view differs from the background`);
  assert(s.lumaStd > 8 && s.colours > 20, `${what}: nearly a flat colour (luma std ${s.lumaStd.toFixed(1)}, ${s.colours} colours)`);
}

/**
 * The raw text of a top-level member of a JSON object text (so that numbers keep the server's
 * spelling: JSON.parse + stringify turns −0.0 into 0, which changes the calibration fingerprint).
 */
export function rawMember(text, key) {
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
export async function serverDecode(bin, pngBytes, calibrationText, tag) {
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
  execFileSync(bin, ['decode', frame, ...calib, '--out', out, '--xyz', '--force'], { stdio: ['ignore', 'pipe', 'pipe'] });
  const npy = readNpy(fs.readFileSync(path.join(out, 'frame_000000_xyz.npy')));
  const tex = await decodePng(new Uint8Array(fs.readFileSync(path.join(out, 'frame_000000_texture.png'))));
  fs.rmSync(dir, { recursive: true, force: true });
  return { shape: npy.shape, xyz: npy.data, texture: tex };
}

/** Compare the page's rebuilt XYZ (whole target + a pixel set through sampleXYZ) with a decode. */
export async function compareGeometry(page, ref, W, H, tol) {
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

export async function compareTexture(page, ref, W, H) {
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
export async function checkFrame(bin, page, init, calibText, encodingText, tag) {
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
      pngBytes = writePng(f.width, f.height, f.channels, mine, `{"params":${encodingText}}`, init.encoding.sample_bits || 8);
    }
    const ref = await serverDecode(bin, pngBytes, calibText, tag);
    const r = await compareGeometry(page, ref, init.width, init.height, 0.05);
    const texWorst = await compareTexture(page, ref, init.width, init.height);
    assert(texWorst <= 1, `texture differs from the server's by ${texWorst} DN`);
    return { ...r, textureWorstDn: texWorst, planesExact };
  } finally {
    await page.evaluate(() => window.fringecast.freeze(false));
  }
}


/** Fetch the live HLS window, decode it with ffmpeg, and compare the frame of `f.index`. */
export async function hlsPlanesCompare(url, init, f, mine) {
  const base = new URL(init.hls, url);
  const list = await (await fetch(base)).text();
  const segs = list.split('\n').filter((l) => l && !l.startsWith('#'));
  const parts = [];
  // fMP4 segments follow their init segment (EXT-X-MAP) and keep the access units' own PTS;
  // MPEG-TS ones are 1.4 s later
  const map = /#EXT-X-MAP:URI="([^"]+)"/.exec(list);
  const fmp4 = init.hls_format === 'fmp4';
  if (fmp4) parts.push(Buffer.from(await (await fetch(new URL(map[1], base))).arrayBuffer()));
  // (a segment may leave the window between the playlist and its fetch: a 404 is skipped,
  // not concatenated into the file)
  for (const s of segs) {
    const r = await fetch(new URL(s, base));
    if (r.ok) parts.push(Buffer.from(await r.arrayBuffer()));
  }
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'fc-hls-'));
  try {
    const file = path.join(dir, fmp4 ? 'window.mp4' : 'window.ts');
    fs.writeFileSync(file, Buffer.concat(parts));
    const probe = JSON.parse(execFileSync('ffprobe', ['-v', 'error', '-select_streams', 'v', '-show_entries', 'frame=pts', '-show_streams', '-of', 'json', file], { maxBuffer: 1 << 28 }).toString());
    const pix = probe.streams[0].pix_fmt;
    const pts = probe.frames.map((x) => x.pts);
    const want = Math.round((f.index * 90000) / init.fps) + (fmp4 ? 0 : 126000);
    const raw = execFileSync('ffmpeg', ['-v', 'error', '-i', file, '-fps_mode', 'passthrough', '-f', 'rawvideo', '-'], { maxBuffer: 1 << 30 });
    const w = f.width, h = f.height;
    // 8-bit 4:2:0, or 10-bit (AV1 and HEVC Main 10 over fMP4): grey layouts only
    const hi = /^yuv420p10le$/.test(pix);
    if (!(/^yuvj?420p$/.test(pix) || hi) || f.channels !== 1) return { equal: true, note: `not compared (${pix}, ${f.channels} channels)`, pixFmt: pix };
    const bps = hi ? 2 : 1;
    const fb = (w * h + 2 * Math.ceil(w / 2) * Math.ceil(h / 2)) * bps;
    const tenSamples = (init.encoding.sample_bits || 8) > 8;
    const differing = (j) => {
      let d = 0;
      if (!hi) {
        const Yj = raw.subarray(j * fb, j * fb + w * h);
        for (let i = 0; i < w * h; i++) if (Yj[i] !== mine[i]) d++;
        return d;
      }
      // 10-bit: the page's image is the 10-bit luma (u16 little-endian bytes) for 10-bit
      // samples, else ⌊(y + 2)/4⌋ (the decoder's rule, as ffmpegCompare)
      for (let i = 0; i < w * h; i++) {
        const y = raw.readUInt16LE(j * fb + 2 * i) & 0x3ff;
        if (tenSamples ? mine.readUInt16LE(2 * i) !== y : mine[i] !== Math.min(255, (y + 2) >> 2)) d++;
      }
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
    if (!res.equal) {
      // (diagnosis: the closest frame of the whole window, and how far it is)
      let best = -1, bestD = Infinity;
      for (let j = 0; j < pts.length; j++) {
        const d = differing(j);
        if (d < bestD) { best = j; bestD = d; }
      }
      Object.assign(res, { closestInWindow: best, closestDiffering: bestD, closestOffsetFrames: best >= 0 ? Math.round(((pts[best] - want) * init.fps) / 90000) : null });
    }
    return res;
  } finally {
    fs.rmSync(dir, { recursive: true, force: true });
  }
}

/** Decode the access units with ffmpeg and compare the last picture with the page's image. */
export function ffmpegCompare(units, f, mine, init) {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'fc-h264-'));
  try {
    const es = Buffer.concat(units.map((u) => Buffer.from(u.data, 'base64')));
    // (the low-latency units: Annex-B H.264 or HEVC, or AV1 temporal units of OBUs)
    const demux = { h264: 'h264', hevc: 'hevc', av1: 'obu' }[init.codec.name] || 'h264';
    const file = path.join(dir, `gop.${demux}`);
    fs.writeFileSync(file, es);
    const probe = JSON.parse(execFileSync('ffprobe', ['-v', 'error', '-f', demux, '-show_streams', '-of', 'json', file]).toString());
    const pix = probe.streams[0].pix_fmt;
    const raw = execFileSync('ffmpeg', ['-v', 'error', '-f', demux, '-i', file, '-fps_mode', 'passthrough', '-f', 'rawvideo', '-'], { maxBuffer: 1 << 30 });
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
    if (f.channels === 1 && (init.encoding.sample_bits || 8) > 8) {
      // 10-bit samples: the 10-bit luma as it is (little-endian u16 bytes, as the page's)
      const s = new Uint16Array(w * h);
      for (let i = 0; i < w * h; i++) s[i] = Y[i] & 0x3ff;
      ref = new Uint8Array(s.buffer);
    } else if (f.channels === 1) {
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
