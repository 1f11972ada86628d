// File formats the tests read and write: NPY (H×W×3 float32, as `fringecast decode --xyz`
// writes), PNG (writing fringecast frames with their iTXt header; reading via the viewer's own
// reader, web/src/png.js, which runs on Node's DecompressionStream).
import zlib from 'node:zlib';
import { decodePng } from '../../web/src/png.js';

export { decodePng };

/** Read a little-endian float32 NPY: {shape, data: Float32Array}. */
export function readNpy(buf) {
  const b = new Uint8Array(buf);
  if (b[0] !== 0x93 || String.fromCharCode(...b.subarray(1, 6)) !== 'NUMPY') throw new Error('not an NPY file');
  const major = b[6];
  const hlen = major >= 2 ? b[8] | (b[9] << 8) | (b[10] << 16) | (b[11] << 24) : b[8] | (b[9] << 8);
  const hstart = major >= 2 ? 12 : 10;
  const header = Buffer.from(b.subarray(hstart, hstart + hlen)).toString('latin1');
  if (!/'descr':\s*'<f4'/.test(header)) throw new Error(`NPY dtype is not <f4: ${header}`);
  if (/'fortran_order':\s*True/.test(header)) throw new Error('Fortran-order NPY');
  const shape = header.match(/'shape':\s*\(([^)]*)\)/)[1].split(',').filter((x) => x.trim()).map((x) => parseInt(x, 10));
  const off = hstart + hlen;
  const n = shape.reduce((a, c) => a * c, 1);
  const data = new Float32Array(n);
  const dv = new DataView(b.buffer, b.byteOffset + off, n * 4);
  for (let i = 0; i < n; i++) data[i] = dv.getFloat32(4 * i, true);
  return { shape, data };
}

const CRC_TABLE = (() => {
  const t = new Uint32Array(256);
  for (let n = 0; n < 256; n++) {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    t[n] = c >>> 0;
  }
  return t;
})();

function crc32(bufs) {
  let c = 0xffffffff;
  for (const b of bufs) for (let i = 0; i < b.length; i++) c = CRC_TABLE[(c ^ b[i]) & 255] ^ (c >>> 8);
  return (c ^ 0xffffffff) >>> 0;
}

function chunk(type, body) {
  const len = Buffer.alloc(4);
  len.writeUInt32BE(body.length);
  const t = Buffer.from(type, 'latin1');
  const crc = Buffer.alloc(4);
  crc.writeUInt32BE(crc32([t, body]));
  return Buffer.concat([len, t, body, crc]);
}

/** An 8-bit grey (channels 1) or RGB (3) PNG, with an uncompressed iTXt `fringecast` header. */
export function writePng(width, height, channels, data, headerJson, bits = 8) {
  const ihdr = Buffer.alloc(13);
  ihdr.writeUInt32BE(width, 0);
  ihdr.writeUInt32BE(height, 4);
  // 10-bit samples (`data`: their little-endian u16 bytes) → 16-bit grey, big-endian
  ihdr[8] = bits > 8 ? 16 : 8;
  ihdr[9] = channels === 1 ? 0 : 2;
  if (bits > 8) {
    const be = Buffer.alloc(data.length);
    for (let i = 0; i + 1 < data.length; i += 2) { be[i] = data[i + 1]; be[i + 1] = data[i]; }
    data = be;
  }
  const stride = width * channels * (bits > 8 ? 2 : 1);
  const raw = Buffer.alloc(height * (stride + 1));
  for (let y = 0; y < height; y++) Buffer.from(data.buffer, data.byteOffset + y * stride, stride).copy(raw, y * (stride + 1) + 1);
  const parts = [Buffer.from([137, 80, 78, 71, 13, 10, 26, 10]), chunk('IHDR', ihdr)];
  if (headerJson) {
    parts.push(chunk('iTXt', Buffer.concat([Buffer.from('fringecast\0\0\0\0\0', 'latin1'), Buffer.from(headerJson, 'utf8')])));
  }
  parts.push(chunk('IDAT', zlib.deflateSync(raw, { level: 1 })), chunk('IEND', Buffer.alloc(0)));
  return Buffer.concat(parts);
}
