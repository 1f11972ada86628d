// A small, exact PNG reader for fringecast frames (8-bit grey or RGB; also grey+alpha and RGBA;
// not interlaced): chunks are parsed here, IDAT is inflated by the browser's
// DecompressionStream('deflate') and the row filters are undone here. Nothing passes through an image pipeline, so there is no colour
// management, premultiplication or resampling: the bytes are the server's bytes.

const SIG = [137, 80, 78, 71, 13, 10, 26, 10];

/** Largest frame accepted, in pixels (same as the Rust default limit). */
export const MAX_PIXELS = 32 << 20;

export function pngSupported() {
  return typeof DecompressionStream === 'function';
}

function u32(b, o) {
  return ((b[o] << 24) | (b[o + 1] << 16) | (b[o + 2] << 8) | b[o + 3]) >>> 0;
}

/** Parse the chunk structure: {width, height, channels, idat: Uint8Array[], header: string|null}. */
export function parsePng(bytes) {
  for (let i = 0; i < 8; i++) {
    if (bytes[i] !== SIG[i]) throw new Error('not a PNG (bad signature)');
  }
  let o = 8;
  let ihdr = null;
  let header = null;
  const idat = [];
  while (o + 8 <= bytes.length) {
    const len = u32(bytes, o);
    const type = String.fromCharCode(bytes[o + 4], bytes[o + 5], bytes[o + 6], bytes[o + 7]);
    const body = o + 8;
    if (body + len + 4 > bytes.length) throw new Error(`truncated PNG chunk ${type}`);
    if (type === 'IHDR') {
      ihdr = {
        width: u32(bytes, body), height: u32(bytes, body + 4), depth: bytes[body + 8],
        colour: bytes[body + 9], interlace: bytes[body + 12],
      };
    } else if (type === 'iTXt' && header === null) {
      // keyword \0 compression-flag compression-method language \0 translated \0 text
      let k = body;
      while (k < body + len && bytes[k] !== 0) k++;
      const keyword = new TextDecoder().decode(bytes.subarray(body, k));
      if (keyword === 'fringecast' && bytes[k + 1] === 0) {
        let p = k + 3;
        while (p < body + len && bytes[p] !== 0) p++;
        p++;
        while (p < body + len && bytes[p] !== 0) p++;
        p++;
        header = new TextDecoder().decode(bytes.subarray(p, body + len));
      }
    } else if (type === 'IDAT') {
      idat.push(bytes.subarray(body, body + len));
    } else if (type === 'IEND') {
      break;
    }
    o = body + len + 4;
  }
  if (!ihdr) throw new Error('PNG without IHDR');
  const CHANNELS = { 0: 1, 2: 3, 4: 2, 6: 4 };
  if (ihdr.depth !== 8 || !CHANNELS[ihdr.colour] || ihdr.interlace !== 0) {
    throw new Error(`PNG is not 8-bit grey/RGB(A) non-interlaced (depth ${ihdr.depth}, colour type ${ihdr.colour}, interlace ${ihdr.interlace})`);
  }
  if (ihdr.width * ihdr.height > MAX_PIXELS || ihdr.width === 0 || ihdr.height === 0) {
    throw new Error(`PNG of ${ihdr.width}×${ihdr.height} is outside the accepted size`);
  }
  return { width: ihdr.width, height: ihdr.height, channels: CHANNELS[ihdr.colour], idat, header };
}

async function inflate(parts) {
  const stream = new Blob(parts).stream().pipeThrough(new DecompressionStream('deflate'));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

/** Undo the PNG row filters of `raw` (h rows of 1 + stride bytes) into `out` (h·stride bytes). */
export function unfilter(raw, width, height, bpp, out) {
  const stride = width * bpp;
  if (raw.length < height * (stride + 1)) throw new Error('PNG image data is too short');
  for (let y = 0; y < height; y++) {
    const f = raw[y * (stride + 1)];
    const src = y * (stride + 1) + 1;
    const dst = y * stride;
    const up = dst - stride;
    switch (f) {
      case 0:
        out.set(raw.subarray(src, src + stride), dst);
        break;
      case 1:
        for (let i = 0; i < bpp; i++) out[dst + i] = raw[src + i];
        for (let i = bpp; i < stride; i++) out[dst + i] = (raw[src + i] + out[dst + i - bpp]) & 255;
        break;
      case 2:
        if (y === 0) out.set(raw.subarray(src, src + stride), dst);
        else for (let i = 0; i < stride; i++) out[dst + i] = (raw[src + i] + out[up + i]) & 255;
        break;
      case 3:
        for (let i = 0; i < stride; i++) {
          const a = i >= bpp ? out[dst + i - bpp] : 0;
          const b = y > 0 ? out[up + i] : 0;
          out[dst + i] = (raw[src + i] + ((a + b) >> 1)) & 255;
        }
        break;
      case 4:
        for (let i = 0; i < stride; i++) {
          const a = i >= bpp ? out[dst + i - bpp] : 0;
          const b = y > 0 ? out[up + i] : 0;
          const c = i >= bpp && y > 0 ? out[up + i - bpp] : 0;
          const p = a + b - c;
          const pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
          const pr = pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
          out[dst + i] = (raw[src + i] + pr) & 255;
        }
        break;
      default:
        throw new Error(`bad PNG filter type ${f} in row ${y}`);
    }
  }
  return out;
}

/** Decode a fringecast PNG frame: {width, height, channels, data: Uint8Array, header}. */
export async function decodePng(bytes, reuse) {
  const p = parsePng(bytes);
  const raw = await inflate(p.idat);
  const n = p.width * p.height * p.channels;
  const out = reuse && reuse.length === n ? reuse : new Uint8Array(n);
  unfilter(raw, p.width, p.height, p.channels, out);
  return { width: p.width, height: p.height, channels: p.channels, data: out, header: p.header };
}
