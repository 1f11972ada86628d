// Decoded H.264 pictures (WebCodecs VideoFrame, from the low-latency channel or from an HLS
// <video>) back to encoded-image bytes, exactly as the Rust decoder reads them
// (crates/codec/src/video/planes.rs `read_frame`): the raw planes come from VideoFrame.copyTo()
// (bit-exact in Chromium), never from a canvas draw (which applies its own colour conversion).
//
// * grey layouts: the Y plane is the image (10-bit: ⌊(y + 2)/4⌋; limited range expanded);
// * grey layouts with 10-bit samples (frame header `sample_bits` 10, pix=gray10s/yuv420p10s):
//   the 10-bit Y plane as it is (a Uint16Array, `bits` 10; crates/video planes.rs
//   `read_samples10`);
// * RGB layouts, 4:4:4: Y = G, U = B, V = R (fringecast writes 4:4:4 only as GBR, matrix 0);
// * RGB layouts, 4:2:0: BT.601 Y′CbCr → RGB, chroma bilinearly upsampled (centre-sited).

const FORMATS = {
  I420: { s: 420, hi: false }, I420P10: { s: 420, hi: true },
  I420A: { s: 420, hi: false },
  I422: { s: 422, hi: false }, I422P10: { s: 422, hi: true },
  I444: { s: 444, hi: false }, I444P10: { s: 444, hi: true },
  NV12: { s: 420, hi: false, nv12: true },
};

export function planeStructure(format) {
  return FORMATS[format] || null;
}

/**
 * Copy the planes of `frame` (a VideoFrame) and convert them to an image of `channels` samples
 * per pixel. Returns {width, height, channels, data, format}. `scratch` keeps buffers between
 * calls; `limited`: the stream is limited range (16–235).
 */
export async function frameToImage(frame, channels, scratch = {}, limited = false, sampleBits = 8) {
  const fmt = frame.format;
  if (/^(RGB|BGR)[XA]$/.test(fmt) && channels === 1 && !limited) return rgbxToGrey(frame, scratch);
  const st = planeStructure(fmt);
  if (!st) throw new Error(`decoded pixel format ${fmt} is not one fringecast writes (8/10-bit 4:2:0 or 4:4:4)`);
  if (sampleBits > 8 && !(st.hi && !st.nv12 && channels === 1 && !limited)) {
    throw new Error(`a stream of ${sampleBits}-bit samples needs full-range 10-bit 4:2:0 or 4:0:0 pictures of a grey layout, got ${fmt}${limited ? ' (limited range)' : ''} with ${channels} channels`);
  }
  const rect = frame.visibleRect;
  const w = rect.width, h = rect.height;
  const bps = st.hi ? 2 : 1;
  const cw = st.s === 444 ? w : Math.ceil(w / 2);
  const ch = st.s === 420 ? Math.ceil(h / 2) : h;
  // Tight layout: Y (w·h), then the chroma planes.
  let layout;
  let size;
  if (st.nv12) {
    layout = [{ offset: 0, stride: w }, { offset: w * h, stride: 2 * cw }];
    size = w * h + 2 * cw * ch;
  } else {
    layout = [
      { offset: 0, stride: w * bps },
      { offset: w * h * bps, stride: cw * bps },
      { offset: w * h * bps + cw * ch * bps, stride: cw * bps },
    ];
    if (fmt === 'I420A') layout.push({ offset: w * h * bps + 2 * cw * ch * bps, stride: w * bps });
    size = layout[layout.length - 1].offset + (fmt === 'I420A' ? w * h : cw * ch) * bps;
  }
  if (!scratch.buf || scratch.buf.byteLength < size) scratch.buf = new ArrayBuffer(size);
  const buf = new Uint8Array(scratch.buf, 0, size);
  await frame.copyTo(buf, { rect: { x: rect.x, y: rect.y, width: w, height: h }, layout });
  // fringecast's H.264 is full range (crates/codec video); Chromium's VideoFrame.colorSpace does
  // not say so reliably (it reports limited range for full-range streams), so the range comes
  // from the init message (`codec.range == "limited"`), not from the frame.
  const n = w * h;
  const Y = st.hi ? new Uint16Array(scratch.buf, 0, n) : buf.subarray(0, n);
  let U, V;
  if (st.nv12) {
    U = new Uint8Array(cw * ch);
    V = new Uint8Array(cw * ch);
    const uv = buf.subarray(n);
    for (let i = 0; i < cw * ch; i++) { U[i] = uv[2 * i]; V[i] = uv[2 * i + 1]; }
  } else if (st.hi) {
    U = new Uint16Array(scratch.buf, layout[1].offset, cw * ch);
    V = new Uint16Array(scratch.buf, layout[2].offset, cw * ch);
  } else {
    U = buf.subarray(layout[1].offset, layout[1].offset + cw * ch);
    V = buf.subarray(layout[2].offset, layout[2].offset + cw * ch);
  }
  if (sampleBits > 8) {
    return { width: w, height: h, channels, data: samples10(Y), format: fmt, bits: 10 };
  }
  const data = planesToImage({ structure: st.s, hi: st.hi, width: w, height: h, Y, U, V, limited }, channels);
  return { width: w, height: h, channels, data, format: fmt, bits: 8 };
}

/** The 10-bit samples of a 10-bit luma plane as they are (a copy, masked to 10 bits). */
export function samples10(Y) {
  const out = new Uint16Array(Y.length);
  for (let i = 0; i < Y.length; i++) out[i] = Y[i] & 0x3ff;
  return out;
}

/**
 * A grey (one-channel) picture from an engine that hands video frames over as RGB only
 * (WebKitGTK's `new VideoFrame(video)`: BGRX): with neutral chroma, full range, every matrix
 * gives R = G = B = Y, so Y is G exactly. A frame whose channels differ is not grey: refused,
 * never read as a lossy guess.
 */
async function rgbxToGrey(frame, scratch) {
  const rect = frame.visibleRect;
  const w = rect.width, h = rect.height;
  const size = 4 * w * h;
  if (!scratch.rgb || scratch.rgb.byteLength < size) scratch.rgb = new Uint8Array(size);
  let px = scratch.rgb.subarray(0, size);
  try {
    await frame.copyTo(px, { rect: { x: rect.x, y: rect.y, width: w, height: h }, layout: [{ offset: 0, stride: 4 * w }] });
  } catch (_) {
    // (WebKitGTK cannot copy a video element's frame out: draw it, unscaled, and read it back)
    if (!scratch.canvas) scratch.canvas = new OffscreenCanvas(w, h);
    const c = scratch.canvas;
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    const g = c.getContext('2d', { willReadFrequently: true, colorSpace: 'srgb' });
    g.drawImage(frame, 0, 0);
    px = g.getImageData(0, 0, w, h).data;
  }
  const data = new Uint8Array(w * h);
  let off = 0;
  for (let i = 0; i < w * h; i++) {
    const r = px[4 * i], g = px[4 * i + 1], b = px[4 * i + 2];
    data[i] = g;
    if (r !== g || b !== g) off++;
  }
  // (a few off-by-one samples from the engine's own rounding are tolerated, not counted as grey)
  if (off > (w * h) / 100) throw new Error(`decoded pixel format ${frame.format}: ${off} of ${w * h} pixels are not grey; fringecast cannot read exact samples from RGB`);
  return { width: w, height: h, channels: 1, data, format: frame.format };
}

/**
 * The conversion itself, on tightly packed planes (Y: w·h; U, V: the chroma planes of the
 * structure 420, 422 or 444), 8-bit (Uint8Array) or 10-bit (Uint16Array, `hi`). Returns the
 * image bytes (`channels` per pixel).
 */
export function planesToImage({ structure, hi, width: w, height: h, Y, U, V, limited }, channels) {
  const n = w * h;
  const cw = structure === 444 ? w : Math.ceil(w / 2);
  const ch = structure === 420 ? Math.ceil(h / 2) : h;
  const out = new Uint8Array(n * channels);
  const yv = (v) => {
    const s = hi ? v * 0.25 : v;
    return limited ? (s - 16) * (255 / 219) : s;
  };
  const r8 = (v) => Math.min(255, Math.max(0, Math.round(v)));
  if (channels === 1) {
    if (!hi && !limited) out.set(Y);
    else if (hi && !limited) for (let i = 0; i < n; i++) out[i] = Math.min(255, (Y[i] + 2) >> 2);
    else for (let i = 0; i < n; i++) out[i] = r8(yv(Y[i]));
    return out;
  }
  if (structure === 444 && !limited) {
    const f = hi ? (v) => Math.min(255, (v + 2) >> 2) : (v) => v;
    for (let i = 0; i < n; i++) {
      out[3 * i] = f(V[i]);
      out[3 * i + 1] = f(Y[i]);
      out[3 * i + 2] = f(U[i]);
    }
    return out;
  }
  // BT.601 (full range unless signalled limited), chroma upsampled bilinearly.
  const cv = (v) => {
    const s = (hi ? v * 0.25 : v) - 128;
    return limited ? s * (255 / 224) : s;
  };
  const f32 = Math.fround;
  const K_R = f32(1.402), K_GB = f32(0.344136), K_GR = f32(0.714136), K_B = f32(1.772);
  const Cb = new Float32Array(cw * ch), Cr = new Float32Array(cw * ch);
  for (let i = 0; i < cw * ch; i++) { Cb[i] = cv(U[i]); Cr[i] = cv(V[i]); }
  // Luma x ↦ chroma coordinate x/2 − 1/4: taps (i0, i1) and the weight of i1 (as the Rust
  // decoder), precomputed per column and row.
  const taps = (n, nc, sub) => {
    const i0 = new Int32Array(n), i1 = new Int32Array(n), f = new Float32Array(n);
    for (let i = 0; i < n; i++) {
      if (!sub) { i0[i] = i1[i] = i; f[i] = 0; continue; }
      const k = i >> 1;
      if (i % 2 === 0) { i0[i] = Math.max(0, k - 1); i1[i] = k; f[i] = 0.75; } else { i0[i] = k; i1[i] = Math.min(k + 1, nc - 1); f[i] = 0.25; }
    }
    return [i0, i1, f];
  };
  const [tx0, tx1, tfx] = taps(w, cw, structure !== 444);
  const [ty0, ty1, tfy] = taps(h, ch, structure === 420);
  for (let y = 0; y < h; y++) {
    const r0 = ty0[y] * cw, r1 = ty1[y] * cw, fy = tfy[y], gy = 1 - fy;
    for (let x = 0; x < w; x++) {
      const x0 = tx0[x], x1 = tx1[x], fx = tfx[x], gx = 1 - fx;
      const b = f32(f32(f32(f32(Cb[r0 + x0] * gx) + f32(Cb[r0 + x1] * fx)) * gy) + f32(f32(f32(Cb[r1 + x0] * gx) + f32(Cb[r1 + x1] * fx)) * fy));
      const r = f32(f32(f32(f32(Cr[r0 + x0] * gx) + f32(Cr[r0 + x1] * fx)) * gy) + f32(f32(f32(Cr[r1 + x0] * gx) + f32(Cr[r1 + x1] * fx)) * fy));
      const yy = yv(Y[y * w + x]);
      const i = 3 * (y * w + x);
      out[i] = r8(f32(yy + f32(K_R * r)));
      out[i + 1] = r8(f32(f32(yy - f32(K_GB * b)) - f32(K_GR * r)));
      out[i + 2] = r8(f32(yy + f32(K_B * b)));
    }
  }
  return out;
}
