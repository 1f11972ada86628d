// Starts and stops `fringecast serve` for the tests.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');

/** The fringecast binary: $FRINGECAST_BIN, else target/release, else target/debug. */
export function findBinary() {
  if (process.env.FRINGECAST_BIN) return process.env.FRINGECAST_BIN;
  for (const p of ['target/release/fringecast', 'target/debug/fringecast']) {
    const f = path.join(root, p);
    if (fs.existsSync(f)) return f;
  }
  throw new Error('no fringecast binary: build it (cargo build -p fringecast) or set FRINGECAST_BIN');
}

/** Start a server; resolves {url, port, proc, stop(), log()} once it prints its address. */
export function startServer({ bin = findBinary(), sources = ['sim:bust'], listen = '127.0.0.1:0', loopFrames = 12, extra = [], timeoutMs = 300000 } = {}) {
  const args = ['serve', '--listen', listen, '--loop-frames', String(loopFrames), ...extra];
  for (const s of sources) args.push('--source', s);
  const proc = spawn(bin, args, { stdio: ['ignore', 'pipe', 'pipe'], env: { ...process.env, RUST_LOG: process.env.RUST_LOG || 'warn' } });
  let out = '';
  const onData = (d) => { out += d.toString(); };
  proc.stdout.on('data', onData);
  proc.stderr.on('data', onData);
  return new Promise((resolve, reject) => {
    const t = setTimeout(() => { proc.kill('SIGKILL'); reject(new Error(`server did not start in ${timeoutMs / 1000} s:\n${out}`)); }, timeoutMs);
    const check = () => {
      const m = out.match(/serving \d+ stream\(s\) at (https?:\/\/[^/\s]+)\//);
      if (m) {
        clearTimeout(t);
        proc.stdout.off('data', check);
        const url = m[1];
        const port = Number(new URL(url).port);
        const stop = () => new Promise((res) => {
          if (proc.exitCode !== null) { res(); return; }
          proc.once('exit', () => res());
          proc.kill('SIGTERM');
          setTimeout(() => proc.kill('SIGKILL'), 5000);
        });
        // With --tls-self-signed (or --tls-cert) the server printed its certificate's SHA-256.
        const fp = out.match(/SHA-256(?: fingerprint)? ([0-9A-F:]{95})/);
        resolve({ url, port, proc, stop, log: () => out, fingerprint: fp ? fp[1] : null });
      }
    };
    proc.stdout.on('data', check);
    proc.once('exit', (code) => { clearTimeout(t); reject(new Error(`server exited with ${code}:\n${out}`)); });
  });
}

export async function metrics(url) {
  const r = await fetch(`${url}/metrics`);
  const text = await r.text();
  const m = {};
  for (const line of text.split('\n')) {
    const x = line.match(/^(\w+)\{([^}]*)\} (\S+)$/);
    if (x) m[`${x[1]}{${x[2]}}`] = Number(x[3]);
  }
  return m;
}

/**
 * Debian's nginx as the caching front of deploy/nginx/fringecast-cache.conf.template, in front
 * of `origin` (a startServer result), on a free loopback port; null when nginx is not
 * installed. Resolves {url, stop}.
 */
export async function startNginx(origin) {
  const bin = ['/usr/sbin/nginx', '/usr/bin/nginx'].find((b) => fs.existsSync(b));
  if (!bin) return null;
  const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
  const prefix = fs.mkdtempSync(path.join(os.tmpdir(), 'fc-nginx-'));
  const net = await import('node:net');
  const port = await new Promise((res) => { const s = net.createServer(); s.listen(0, '127.0.0.1', () => { const p = s.address().port; s.close(() => res(p)); }); });
  const listen = `127.0.0.1:${port}`;
  let conf = fs.readFileSync(path.join(root, 'deploy/nginx/fringecast-cache.conf.template'), 'utf8')
    .replaceAll('@PREFIX@', prefix).replaceAll('@LISTEN@', listen)
    .replaceAll('@ORIGIN@', new URL(origin.url).host).replaceAll('@HLS_DIR@', prefix);
  if (process.getuid && process.getuid() === 0) conf = `user root;\n${conf}`;
  fs.writeFileSync(path.join(prefix, 'nginx.conf'), conf);
  const proc = spawn(bin, ['-p', prefix, '-c', path.join(prefix, 'nginx.conf'), '-g', 'daemon off;'], { stdio: 'ignore' });
  const url = `http://${listen}`;
  for (let i = 0; i < 100; i++) {
    try { if ((await fetch(`${url}/streams`)).ok) break; } catch (_) { /* not yet */ }
    await new Promise((r) => setTimeout(r, 100));
  }
  const stop = () => new Promise((res) => {
    if (proc.exitCode !== null) { res(); return; }
    proc.once('exit', () => { fs.rmSync(prefix, { recursive: true, force: true }); res(); });
    proc.kill('SIGTERM');
  });
  return { url, stop };
}
