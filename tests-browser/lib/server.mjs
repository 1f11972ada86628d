// Starts and stops `fringecast serve` for the tests.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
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
