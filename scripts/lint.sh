#!/usr/bin/env bash
# Lints, docs and the build without FFmpeg or OpenCV, with warnings denied (clippy.toml; the
# lints are in Cargo.toml's [workspace.lints]). scripts/test.sh runs it beside the tests.
set -euo pipefail
cd "$(dirname "$0")/.."
# Clippy checks the dependencies once in check mode; the second run reuses them. Test code may
# unwrap (a failed unwrap is a failed test): clippy.toml allows it in #[test] functions, the
# second run also in the helpers of the test crates. The second run's --benches type-checks
# every bench target (a `cargo bench --no-run` would build the whole dependency tree again in
# the bench profile, minutes of CI for nothing more than linking).
cargo clippy --workspace --lib --bins --examples --locked -- -D warnings
cargo clippy --workspace --tests --benches --locked -- -D warnings \
  -A clippy::unwrap_used -A clippy::expect_used
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --lib --locked
# The core path (capture → 3D → PNG/JPEG frames) builds without FFmpeg or OpenCV.
cargo check -p fringecast --no-default-features --locked
for crate in fringecast-codec "fringecast --no-default-features"; do
  # shellcheck disable=SC2086
  if cargo tree --locked -e normal -p $crate | grep -E "ffmpeg|opencv"; then
    echo "lint.sh: $crate must not depend on FFmpeg or OpenCV" >&2
    exit 1
  fi
done
echo "lint.sh: clippy, doc and the build without FFmpeg/OpenCV passed"
