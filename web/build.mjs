// Builds the viewer into dist/: dist/index.html (no-cache page) and dist/app/app-HASH.js,
// dist/app/app-HASH.css (content-hashed, served from /app/ with a long cache lifetime).
// `node build.mjs --watch` rebuilds on change. The Rust server embeds dist/ at compile time
// (crates/stream/build.rs).
import * as esbuild from 'esbuild';
import { createHash } from 'node:crypto';
import { mkdirSync, readFileSync, rmSync, writeFileSync, readdirSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const dist = join(here, 'dist');
const watch = process.argv.includes('--watch');

function hash(bytes) {
  return createHash('sha256').update(bytes).digest('hex').slice(0, 12);
}

async function bundle(entry, format, define = {}) {
  const r = await esbuild.build({
    entryPoints: [join(here, entry)],
    bundle: true, format, target: ['es2022'], minify: true, sourcemap: false,
    write: false, legalComments: 'eof', logLevel: 'warning', define,
  });
  return r.outputFiles[0].contents;
}

async function build() {
  // The network/decode worker is a classic script (widest support); the page is an ES module.
  const worker = await bundle('src/worker.js', 'iife');
  const workerName = `worker-${hash(worker)}.js`;
  const js = await bundle('src/main.js', 'esm', { __FRINGECAST_WORKER__: JSON.stringify(`/app/${workerName}`) });
  const css = readFileSync(join(here, 'src/style.css'));
  rmSync(dist, { recursive: true, force: true });
  mkdirSync(join(dist, 'app'), { recursive: true });
  const jsName = `app-${hash(js)}.js`;
  const cssName = `app-${hash(css)}.css`;
  writeFileSync(join(dist, 'app', jsName), js);
  writeFileSync(join(dist, 'app', workerName), worker);
  writeFileSync(join(dist, 'app', cssName), css);
  const html = readFileSync(join(here, 'index.html'), 'utf8')
    .replace('%JS%', `/app/${jsName}`).replace('%CSS%', `/app/${cssName}`);
  writeFileSync(join(dist, 'index.html'), html);
  const files = readdirSync(join(dist, 'app'));
  console.log(`web: built dist/index.html and dist/app/{${files.join(', ')}} (${(js.length / 1024).toFixed(0)} KiB JS)`);
}

await build();
if (watch) {
  const { watch: fsWatch } = await import('node:fs');
  let t = null;
  for (const p of ['src', 'index.html']) {
    fsWatch(join(here, p), { recursive: true }, () => {
      clearTimeout(t);
      t = setTimeout(() => build().catch((e) => console.error(e.message)), 100);
    });
  }
}
