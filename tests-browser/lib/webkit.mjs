// WebKit (Safari's engine) for the browser tests: Debian's WebKitGTK MiniBrowser driven by
// WebKitWebDriver (package webkit2gtk-driver) through the plain W3C WebDriver HTTP API, on an Xvfb
// display of its own (a free display number, found from the X lock files).
//
// `launchWebKit()` resolves {page, close, capabilities}: `page` offers the small part of
// Playwright's Page that lib/checks.mjs uses (`evaluate`, `waitForFunction`, `waitForTimeout`,
// `goto`), plus `screenshot(selector)` (PNG bytes of the viewport or an element) and
// `actions(list)` (W3C input actions, e.g. pointers of pointerType "touch").
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';

export const DRIVER = process.env.WEBKIT_WEBDRIVER || '/usr/bin/WebKitWebDriver';
export const MINIBROWSER = process.env.WEBKIT_MINIBROWSER || '/usr/lib/x86_64-linux-gnu/webkit2gtk-4.1/MiniBrowser';

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

export function webkitAvailable() {
  const missing = [DRIVER, MINIBROWSER, '/usr/bin/Xvfb'].filter((f) => !fs.existsSync(f));
  return missing.length ? `not installed: ${missing.join(', ')} (scripts/install-deps.sh installs webkit2gtk-driver and xvfb)` : null;
}

function freePort() {
  return new Promise((resolve, reject) => {
    const s = net.createServer();
    s.once('error', reject);
    s.listen(0, '127.0.0.1', () => { const p = s.address().port; s.close(() => resolve(p)); });
  });
}

/** Xvfb on the first display from 90 with no lock file; resolves {display, stop}. */
async function startXvfb(width, height) {
  for (let n = 90 + (process.pid % 50); n < 400; n++) {
    if (fs.existsSync(`/tmp/.X${n}-lock`) || fs.existsSync(`/tmp/.X11-unix/X${n}`)) continue;
    const proc = spawn('Xvfb', [`:${n}`, '-screen', '0', `${width}x${height}x24`, '-nolisten', 'tcp'], { stdio: 'ignore' });
    let exited = false;
    proc.once('exit', () => { exited = true; });
    // Ready when its socket appears (or it exits: the display was taken meanwhile).
    for (let i = 0; i < 100 && !exited && !fs.existsSync(`/tmp/.X11-unix/X${n}`); i++) await sleep(100);
    if (exited || !fs.existsSync(`/tmp/.X11-unix/X${n}`)) { proc.kill('SIGKILL'); continue; }
    const stop = () => new Promise((r) => {
      if (proc.exitCode !== null) { r(); return; }
      proc.once('exit', () => r());
      proc.kill('SIGTERM');
      setTimeout(() => proc.kill('SIGKILL'), 3000);
    });
    return { display: `:${n}`, stop };
  }
  throw new Error('no free X display for Xvfb');
}

class WebDriverError extends Error {}

/**
 * Start Xvfb, WebKitWebDriver and a MiniBrowser session. `acceptInsecureCerts`: accept the
 * self-signed certificate of `serve --tls-self-signed`.
 */
export async function launchWebKit({ width = 960, height = 720, acceptInsecureCerts = false } = {}) {
  const why = webkitAvailable();
  if (why) throw new Error(why);
  const x = await startXvfb(width + 200, height + 200);
  const port = await freePort();
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'wk-'));
  const driver = spawn(DRIVER, [`--port=${port}`], {
    stdio: ['ignore', 'pipe', 'pipe'],
    env: { ...process.env, DISPLAY: x.display, XDG_CACHE_HOME: profile, XDG_DATA_HOME: profile, WEBKIT_DISABLE_COMPOSITING_MODE: process.env.WEBKIT_DISABLE_COMPOSITING_MODE || '' },
  });
  let log = '';
  driver.stdout.on('data', (d) => { log += d; });
  driver.stderr.on('data', (d) => { log += d; });
  const base = `http://127.0.0.1:${port}`;
  const wd = async (method, p, body) => {
    const t0 = Date.now();
    let r;
    try {
      r = await fetch(base + p, { method, headers: { 'content-type': 'application/json' }, body: body === undefined ? undefined : JSON.stringify(body) });
    } catch (e) {
      // (undici's "fetch failed" names nothing: say what failed, after how long, whether the
      // driver is still running, and what it last logged)
      const cause = e.cause ? `${e.cause.code || ''} ${e.cause.message || e.cause}`.trim() : 'no cause given';
      const alive = driver.exitCode === null && driver.signalCode === null ? 'still running' : `exited (${driver.exitCode ?? driver.signalCode})`;
      throw new Error(`WebDriver ${method} ${p} failed after ${Date.now() - t0} ms: ${cause}; WebKitWebDriver ${alive}; its log ends:\n${log.slice(-2000)}`);
    }
    const j = await r.json();
    if (!r.ok || (j.value && j.value.error)) throw new WebDriverError(`WebDriver ${method} ${p}: ${JSON.stringify(j.value).slice(0, 500)}`);
    return j.value;
  };
  const cleanup = async () => {
    driver.kill('SIGTERM');
    await x.stop();
    fs.rmSync(profile, { recursive: true, force: true });
  };
  try {
    for (let i = 0; ; i++) {
      try {
        const s = await wd('GET', '/status');
        if (s.ready) break;
      } catch (e) {
        if (i > 100) throw new Error(`WebKitWebDriver did not start: ${e.message}\n${log}`);
      }
      await sleep(100);
    }
    const session = await wd('POST', '/session', {
      capabilities: {
        alwaysMatch: {
          acceptInsecureCerts,
          'webkitgtk:browserOptions': { binary: MINIBROWSER, args: ['--automation'] },
        },
      },
    });
    const id = session.sessionId;
    const S = (p) => `/session/${id}${p}`;
    await wd('POST', S('/timeouts'), { script: 180000, pageLoad: 120000 });
    await wd('POST', S('/window/rect'), { x: 0, y: 0, width, height }).catch(() => {});
    const page = new WebKitPage(wd, S, session.capabilities);
    const close = async () => {
      await wd('DELETE', S('')).catch(() => {});
      await cleanup();
    };
    return { page, close, capabilities: session.capabilities, log: () => log };
  } catch (e) {
    await cleanup();
    throw e;
  }
}

class WebKitPage {
  constructor(wd, S, caps) {
    this.wd = wd;
    this.S = S;
    this.caps = caps;
  }

  async goto(url) {
    await this.wd('POST', this.S('/url'), { url });
  }

  /** Run `fn(arg)` in the page (it may return a promise); resolves its JSON value. */
  async evaluate(fn, arg) {
    const script = `const done = arguments[arguments.length - 1];
      Promise.resolve().then(() => (${fn.toString()})(arguments[0]))
        .then((v) => done({ v: v === undefined ? null : v }), (e) => done({ e: String(e && e.stack || e) }));`;
    const r = await this.wd('POST', this.S('/execute/async'), { script, args: [arg === undefined ? null : arg] });
    if (r && r.e) throw new Error(`in WebKit: ${r.e}`);
    return r ? r.v : null;
  }

  async waitForFunction(fn, arg, { timeout = 30000, polling = 200 } = {}) {
    const t0 = Date.now();
    for (;;) {
      if (await this.evaluate(fn, arg)) return;
      if (Date.now() - t0 > timeout) throw new Error(`timeout ${timeout} ms exceeded`);
      await sleep(polling);
    }
  }

  waitForTimeout(ms) { return sleep(ms); }

  /** PNG bytes: the viewport, or the element matching `selector`. */
  async screenshot(selector) {
    if (!selector) return Buffer.from(await this.wd('GET', this.S('/screenshot')), 'base64');
    const el = await this.wd('POST', this.S('/element'), { using: 'css selector', value: selector });
    const ref = el['element-6066-11e4-a52e-4f735466cecf'];
    return Buffer.from(await this.wd('GET', this.S(`/element/${ref}/screenshot`)), 'base64');
  }

  /** W3C actions (`POST /actions`), then release them. */
  async actions(list) {
    try {
      await this.wd('POST', this.S('/actions'), { actions: list });
    } finally {
      await this.wd('DELETE', this.S('/actions')).catch(() => {});
    }
  }
}
