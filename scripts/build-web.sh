#!/usr/bin/env bash
# Builds the browser viewer (web/ → web/dist), which the Rust build then embeds into the
# fringecast binary (crates/stream/build.rs). Idempotent: `npm ci` installs exactly what
# web/package-lock.json pins (three, hls.js, esbuild), then esbuild bundles. Without this step the
# binary still builds and serves a placeholder page at /.
set -euo pipefail
cd "$(dirname "$0")/../web"

if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
  echo "build-web.sh: node and npm are needed (scripts/install-deps.sh installs them)" >&2
  exit 1
fi
npm ci --no-audit --no-fund --loglevel=error
npm run --silent build
