// Debian's Chromium driven by playwright-core: a fresh profile through launchPersistentContext,
// headless, WebGL2 on SwiftShader (ANGLE's CPU renderer, so no GPU is needed). No browser is
// ever downloaded.
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

export const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';

export const ARGS = [
  '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync',
  '--autoplay-policy=no-user-gesture-required',
  '--enable-unsafe-swiftshader', '--use-angle=swiftshader',
];

/** Chromium; `context`: more Playwright context options (hasTouch, isMobile, ignoreHTTPSErrors…). */
export async function launch({ extraArgs = [], viewport = { width: 960, height: 720 }, context = {} } = {}) {
  if (!fs.existsSync(CHROMIUM)) throw new Error(`${CHROMIUM} not found (apt-get install chromium, or set CHROMIUM)`);
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'chr-profile-'));
  const ctx = await chromium.launchPersistentContext(dir, {
    executablePath: CHROMIUM, headless: true, viewport, args: [...ARGS, ...extraArgs], ...context,
  });
  const close = async () => {
    await ctx.close().catch(() => {});
    fs.rmSync(dir, { recursive: true, force: true });
  };
  return { ctx, close };
}

/**
 * A page of `ctx` (its first tab, or with `fresh` a new one) that records console errors and
 * page errors.
 */
export async function openPage(ctx, url, { init, fresh = false } = {}) {
  const page = (!fresh && ctx.pages()[0]) || (await ctx.newPage());
  const log = [];
  page.on('console', (m) => { if (m.type() === 'error' || m.type() === 'warning') log.push(`${m.type()}: ${m.text()}`); });
  page.on('pageerror', (e) => log.push(`pageerror: ${e.message}`));
  if (init) await page.addInitScript(init);
  await page.goto(url);
  return { page, log };
}
