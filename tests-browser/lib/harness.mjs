// The browser tests' runner: options, the test list, fixtures and the report.
//
// A test names the fixtures it needs (`await t.use('live')`); a fixture is set up the first time
// a test asks for it and kept for the next test that asks, so the whole suite starts one server
// and one browser, and any one test still runs alone (`--only NAME`) with what it needs. A test
// that changes a fixture beyond use (stops the server, navigates the page away) takes it
// (`await t.take(NAME)`): it is torn down after that test, what was built on it (the `live` page
// on the `server`) is torn down at once, and a later test gets fresh ones.
// Everything a test starts for itself goes to `t.cleanup(fn)`, run when the test ends, pass or fail.
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { launch, openPage } from './browser.mjs';
import { startServer, findBinary } from './server.mjs';
import { assert, rawMember, waitFor } from './checks.mjs';

const here = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');

/** `--bin PATH --out DIR --only NAME,NAME --seconds N` (README in this folder). */
export function options(argv = process.argv.slice(2)) {
  const arg = (name, dflt) => {
    const i = argv.indexOf(name);
    return i >= 0 ? argv[i + 1] : dflt;
  };
  const only = arg('--only', '');
  return {
    bin: arg('--bin', null) || findBinary(),
    out: path.resolve(arg('--out', path.join(here, 'results'))),
    only: only ? only.split(',') : null,
    seconds: Number(arg('--seconds', '6')),
  };
}

/**
 * The fixtures every test may ask for:
 * - `server`: `fringecast serve --source sim:bust --loop-frames 4` on a free loopback port;
 * - `tlsServer`: the same with `--tls-self-signed` (HTTPS and WSS; the browsers ignore the
 *   certificate error, the tests check the printed fingerprint's form);
 * - `browser`: one headless Chromium (lib/browser.mjs);
 * - `live`: a page of that browser on the server's low-latency channel, past its first three
 *   frames and two seconds more, with the init message (`init`, `initText`) and its raw
 *   `calibration` and `encoding` members (`calibText`, `encodingText`), and the page's console
 *   log (kept in the report).
 */
const NEEDS = { live: ['server', 'browser'] };
const FIXTURES = {
  async server(s) {
    const server = await startServer({ bin: s.opts.bin, loopFrames: 4 });
    s.log(`# server at ${server.url} (sim:bust)`);
    return { value: server, teardown: () => server.stop() };
  },
  async tlsServer(s) {
    const server = await startServer({ bin: s.opts.bin, loopFrames: 4, extra: ['--tls-self-signed'] });
    assert(server.url.startsWith('https://'), `not an HTTPS server: ${server.url}`);
    assert(server.fingerprint, `no SHA-256 fingerprint printed:\n${server.log()}`);
    s.log(`# TLS server at ${server.url} (sim:bust, self-signed, SHA-256 ${server.fingerprint})`);
    return { value: server, teardown: () => server.stop() };
  },
  async browser() {
    const b = await launch();
    return { value: b, teardown: () => b.close() };
  },
  async live(s) {
    const server = await s.use('server');
    const { ctx } = await s.use('browser');
    const { page, log } = await openPage(ctx, `${server.url}/?mode=lowlatency`, { fresh: true });
    s.pageLogs.push(log);
    await waitFor(page, () => window.fringecast && window.fringecast.stats.framesRendered >= 3, null, 90000, 'three rendered frames');
    await page.waitForTimeout(2000);
    const init = await page.evaluate(() => window.fringecast.init);
    const initText = await page.evaluate(() => window.fringecast.initText);
    const calibText = rawMember(initText, 'calibration');
    const encodingText = rawMember(initText, 'encoding');
    assert(calibText && encodingText, 'cannot find calibration/encoding in the init text');
    return { value: { page, log, server, init, initText, calibText, encodingText }, teardown: () => page.close().catch(() => {}) };
  },
};

export class Suite {
  constructor(opts = options()) {
    this.opts = opts;
    this.bin = opts.bin;
    this.out = opts.out;
    this.seconds = opts.seconds;
    this.tests = [];
    this.live = new Map(); // fixture name → Promise<{value, teardown}>
    this.cleanups = [];
    this.pageLogs = []; // console logs of the `live` pages, in the report
    this.report = { binary: opts.bin, started: new Date().toISOString(), host: { cpus: os.cpus().length, load: os.loadavg() }, tests: {}, measurements: {} };
  }

  log(...a) { console.log(...a); }

  /** Register a test; they run in the order registered. */
  test(name, fn) { this.tests.push({ name, fn }); }

  /** The fixture `name`, set up on first use and kept for the tests after. */
  async use(name) {
    assert(FIXTURES[name], `no fixture ${name}`);
    if (!this.live.has(name)) {
      const p = FIXTURES[name](this);
      this.live.set(name, p);
      p.catch(() => this.live.delete(name)); // a failed set-up is tried again by the next test
    }
    return (await this.live.get(name)).value;
  }

  /** The fixture `name`, for this test alone: torn down when the test ends. */
  async take(name) {
    const value = await this.use(name);
    const f = await this.live.get(name);
    this.live.delete(name);
    await this.drop((n) => (NEEDS[n] || []).includes(name));
    this.cleanup(f.teardown);
    return value;
  }

  /** Tear down now the kept fixtures whose names pass `which`. */
  async drop(which) {
    for (const name of [...this.live.keys()].filter(which)) {
      const p = this.live.get(name);
      this.live.delete(name);
      await p.then((f) => f.teardown(), () => {}).catch((e) => this.log(`# teardown of ${name}: ${e}`));
    }
  }

  /** Run `fn` when the current test ends (last registered, first run). */
  cleanup(fn) { this.cleanups.push(fn); }

  async endTest() {
    while (this.cleanups.length) {
      try { await this.cleanups.pop()(); } catch (e) { this.log(`# cleanup: ${e}`); }
    }
  }

  /** Run the selected tests, tear the fixtures down, write OUT/report.json; resolves the failure count. */
  async run() {
    const { only } = this.opts;
    if (only) {
      const unknown = only.filter((n) => !this.tests.some((t) => t.name === n));
      if (unknown.length) throw new Error(`no test named ${unknown.join(', ')}; the tests: ${this.tests.map((t) => t.name).join(', ')}`);
    }
    fs.mkdirSync(this.out, { recursive: true });
    this.log(`# fringecast browser tests — ${this.bin}`);
    let failures = 0;
    try {
      for (const { name, fn } of this.tests) {
        if (only && !only.includes(name)) continue;
        const t0 = Date.now();
        try {
          const info = await fn(this);
          const s = ((Date.now() - t0) / 1000).toFixed(1);
          this.report.tests[name] = { ok: true, seconds: Number(s), ...(info || {}) };
          this.log(`ok - ${name} (${s} s)${info && info.note ? ` — ${info.note}` : ''}`);
        } catch (e) {
          failures++;
          this.report.tests[name] = { ok: false, error: String(e.stack || e) };
          this.log(`not ok - ${name}\n  ${String(e.stack || e).split('\n').join('\n  ')}`);
        } finally {
          await this.endTest();
        }
      }
    } finally {
      // Pages before the browser, the browser before the server.
      for (const name of ['live', 'browser', 'server', 'tlsServer']) await this.drop((n) => n === name);
    }
    const r = this.report;
    const pageLog = this.pageLogs.flat();
    if (pageLog.length) r.pageLog = pageLog.slice(0, 50);
    r.finished = new Date().toISOString();
    fs.writeFileSync(path.join(this.out, 'report.json'), JSON.stringify(r, null, 2));
    if (r.measurements.lowlatency) this.log(`# measurements: ${JSON.stringify(r.measurements.lowlatency)}`);
    if (r.measurements.hls) this.log(`# hls: ${JSON.stringify(r.measurements.hls)}`);
    this.log(`# report: ${path.join(this.out, 'report.json')}`);
    this.log(failures ? `# ${failures} test(s) failed` : '# all tests passed');
    return failures;
  }
}
