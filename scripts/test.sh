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
# The tests' build, then the tests, and beside them the lints and docs (scripts/lint.sh) at
# the lowest priority: they take the CPU the tests leave idle (servers, cameras and browsers
# waiting). They start once cargo runs its first test binary, when it holds no build lock
# (before, the two would queue on it). Their output comes after the tests'.
cargo test --workspace --locked --no-run
test_log=target/test-sh-tests.log
lint_log=target/test-sh-lint.log
: >"$test_log"
(cargo test --workspace --locked 2>&1 | tee "$test_log") &
test_pid=$!
(
  until grep -q ' Running ' "$test_log" || ! kill -0 "$test_pid" 2>/dev/null; do sleep 1; done
  exec nice -n 19 bash scripts/lint.sh
) >"$lint_log" 2>&1 &
lint_pid=$!
test_ok=0
wait "$test_pid" || test_ok=$?
if [ "$test_ok" != 0 ]; then
  pkill -P "$lint_pid" 2>/dev/null || true
  echo "test.sh: cargo test failed (above)" >&2
  exit 1
fi
lint_ok=0
wait "$lint_pid" || lint_ok=$?
cat "$lint_log"
if [ "$lint_ok" != 0 ]; then
  echo "test.sh: the lint and doc checks failed (above)" >&2
  exit 1
fi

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
