// A tiny stand-in for `fringecast serve` that replays encoded PNG frames (files written by
// `fringecast encode`, with their parameters and calibration embedded) over the same protocol:
// `GET /` and `/app/*` from web/dist, `GET /streams`, and `/ws/replay` (init message, then on
// any client message one binary unit per frame at `fps`). It lets the tests show the viewer
// frames the live pipeline never sends (a Bayer texture, for one).
import crypto from 'node:crypto';
import fs from 'node:fs';
import http from 'node:http';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { parsePng } from '../../web/src/png.js';

const dist = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../../web/dist');
const TYPES = { '.html': 'text/html; charset=utf-8', '.js': 'text/javascript; charset=utf-8', '.css': 'text/css; charset=utf-8' };

function frame(opcode, payload) {
  const n = payload.length;
  const head = n < 126 ? Buffer.from([0x80 | opcode, n]) : n < 65536 ? Buffer.from([0x80 | opcode, 126, n >> 8, n & 255]) : Buffer.alloc(10);
  if (n >= 65536) {
    head[0] = 0x80 | opcode;
    head[1] = 127;
    head.writeBigUInt64BE(BigInt(n), 2);
  }
  return Buffer.concat([head, payload]);
}

function unit(index, png) {
  const h = Buffer.alloc(24);
  h.write('FCAU', 0, 'latin1');
  h[4] = 1;
  h[5] = 1 | 4; // key frame, PNG payload
  h.writeBigUInt64LE(BigInt(index), 8);
  h.writeBigUInt64LE(BigInt(Math.round(Date.now() * 1000)), 16);
  return Buffer.concat([h, png]);
}

/** Serve `files` (encoded PNG frames) as stream "replay"; resolves {url, stop, initText}. */
export async function startReplay(files, { fps = 10 } = {}) {
  const pngs = files.map((f) => fs.readFileSync(f));
  const header = JSON.parse(parsePng(new Uint8Array(pngs[0])).header);
  const p = header.params;
  const initText = JSON.stringify({
    type: 'init', protocol: 1, stream: 'replay', width: p.width, height: p.height,
    bayer: p.texture.mode === 'bayer' ? p.texture.cfa : null, fps, codec: { name: 'png' },
    encoding: p, calibration: header.calibration, hls: null,
    lowlatency: { subscribe: { type: 'subscribe', channel: 'lowlatency' }, header_bytes: 24 },
  });
  const server = http.createServer((req, res) => {
    const u = new URL(req.url, 'http://x');
    if (u.pathname === '/streams') {
      res.setHeader('content-type', 'application/json');
      res.end(JSON.stringify({ streams: [{ id: 'replay', width: p.width, height: p.height, fps, codec: 'png', layout: p.layout, websocket: '/ws/replay', hls: null }] }));
      return;
    }
    const file = u.pathname === '/' ? 'index.html' : u.pathname.startsWith('/app/') ? u.pathname.slice(1) : null;
    const full = file && path.join(dist, path.normalize(file));
    if (full && full.startsWith(dist) && fs.existsSync(full)) {
      res.setHeader('content-type', TYPES[path.extname(full)] || 'application/octet-stream');
      res.end(fs.readFileSync(full));
      return;
    }
    res.statusCode = 404;
    res.end('no such file\n');
  });
  const sockets = new Set();
  server.on('upgrade', (req, socket) => {
    if (!req.url.startsWith('/ws/replay')) { socket.destroy(); return; }
    const accept = crypto.createHash('sha1').update(`${req.headers['sec-websocket-key']}258EAFA5-E914-47DA-95CA-C5AB0DC85B11`).digest('base64');
    socket.write(`HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: ${accept}\r\n\r\n`);
    socket.write(frame(1, Buffer.from(initText)));
    sockets.add(socket);
    let timer = null;
    let index = 0;
    socket.on('data', () => {
      // Any client message (the subscription): start the units.
      if (timer) return;
      timer = setInterval(() => {
        socket.write(frame(2, unit(index, pngs[index % pngs.length])));
        index++;
      }, 1000 / fps);
    });
    const end = () => { clearInterval(timer); sockets.delete(socket); };
    socket.on('close', end);
    socket.on('error', end);
  });
  await new Promise((r) => server.listen(0, '127.0.0.1', r));
  const url = `http://127.0.0.1:${server.address().port}`;
  const stop = () => new Promise((r) => {
    for (const s of sockets) s.destroy();
    server.close(() => r());
  });
  return { url, stop, initText };
}
