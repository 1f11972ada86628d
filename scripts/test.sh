#!/usr/bin/env bash
# The whole test suite, as CI runs it. Installs what is missing first (Debian packages), then
# runs every Rust test and checks that the benchmarks compile.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/install-deps.sh

if ! command -v cargo >/dev/null 2>&1; then
  echo "test.sh: cargo not found; install Rust (https://rustup.rs) first" >&2
  exit 1
fi

cargo fmt --all -- --check
cargo test --workspace --locked
cargo bench --workspace --locked --no-run
