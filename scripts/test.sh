#!/usr/bin/env bash
# The whole test suite, as CI runs it. Installs what is missing first (Debian packages), builds
# the browser viewer (the Rust build embeds it), runs every Rust test, checks that the benchmarks
# compile, then runs the browser tests (Debian's Chromium, headless) against `fringecast serve`.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/install-deps.sh

if ! command -v cargo >/dev/null 2>&1; then
  echo "test.sh: cargo not found; install Rust (https://rustup.rs) first" >&2
  exit 1
fi

bash scripts/build-web.sh

cargo fmt --all -- --check
cargo test --workspace --locked
# Lints and docs with warnings denied (clippy.toml; the lints are in Cargo.toml's
# [workspace.lints]). Clippy checks the dependencies once in check mode; the check below reuses
# them.
# Test code may unwrap (a failed unwrap is a failed test): clippy.toml allows it in #[test]
# functions, the second run also in the helpers of the test crates.
cargo clippy --workspace --lib --bins --examples --locked -- -D warnings
cargo clippy --workspace --tests --benches --locked -- -D warnings \
  -A clippy::unwrap_used -A clippy::expect_used
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --lib --locked
# The core path (capture → 3D → PNG/JPEG frames) builds without FFmpeg or OpenCV.
cargo check -p fringecast --no-default-features --locked
for crate in fringecast-codec "fringecast --no-default-features"; do
  # shellcheck disable=SC2086
  if cargo tree --locked -e normal -p $crate | grep -E "ffmpeg|opencv"; then
    echo "test.sh: $crate must not depend on FFmpeg or OpenCV" >&2
    exit 1
  fi
done
# The benches must compile: the clippy run above with --benches type-checks every bench
# target (a `cargo bench --no-run` would build the whole dependency tree again in the bench
# profile, minutes of CI for nothing more than linking).

# Fuzzing (docs/fuzzing.md): the crashers the fuzzers found are regression tests in
# `cargo test` above (crates/fuzzing/tests/replay.rs, every committed corpus and crasher
# through the targets' own functions). Building the instrumented fuzzers
# takes well over 3 minutes, so replaying every target over its committed corpus is opt-in:
# FRINGECAST_FUZZ_CORPUS=1.
if [ "${FRINGECAST_FUZZ_CORPUS:-0}" = 1 ]; then
  bash scripts/fuzz.sh corpus
fi

# The Python package (python/, docs/python.md): built into a fresh venv with the dev profile,
# reusing the workspace build above; its pytest suite compares against target/debug/fringecast.
# FRINGECAST_SKIP_PYTHON_TESTS=1 skips it.
if [ "${FRINGECAST_SKIP_PYTHON_TESTS:-0}" = 1 ]; then
  echo "test.sh: Python tests skipped (FRINGECAST_SKIP_PYTHON_TESTS=1)"
else
  if [ ! -x target/debug/fringecast ]; then cargo build --workspace --locked --bins; fi
  bash scripts/test-python.sh
fi

# Browser tests: the binary cargo test built (it embeds web/dist), Debian's Chromium headless,
# including phone-sized touch emulation, and WebKit (WebKitGTK's MiniBrowser through
# WebKitWebDriver on an Xvfb display the runner starts), both also over HTTPS/WSS from
# `serve --tls-self-signed` (tests-browser/README.md). FRINGECAST_SKIP_BROWSER_TESTS=1 skips them.
if [ "${FRINGECAST_SKIP_BROWSER_TESTS:-0}" = 1 ]; then
  echo "test.sh: browser tests skipped (FRINGECAST_SKIP_BROWSER_TESTS=1)"
  exit 0
fi
# `cargo test --workspace` built target/debug/fringecast for the CLI tests (same features; a
# `cargo build -p fringecast` would resolve features differently and rebuild dependencies)
if [ ! -x target/debug/fringecast ]; then cargo build --workspace --locked --bins; fi
(cd tests-browser && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --no-audit --no-fund --loglevel=error)
node tests-browser/run.mjs --bin target/debug/fringecast
