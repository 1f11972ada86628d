#!/usr/bin/env bash
# Build the fuzz targets (libFuzzer through libfuzzer-sys) on a stable toolchain and run them.
#   scripts/fuzz.sh build                 build every target
#   scripts/fuzz.sh run TARGET [SECONDS [FLAGS...]]  fuzz TARGET (default 60 s), new inputs
#                                         into fuzz/corpus/TARGET, crashes into
#                                         fuzz/artifacts/TARGET, with fuzz/dicts/TARGET.dict
#                                         when there is one; FLAGS go to libFuzzer
#                                         (e.g. -max_len=131072 for the fMP4 targets)
#   scripts/fuzz.sh merge TARGET          minimise fuzz/corpus/TARGET (-merge=1)
#   scripts/fuzz.sh corpus                every target once over its committed corpus (CI)
# The coverage instrumentation is LLVM's sanitizer-coverage pass, asked for with -C flags that
# stable rustc accepts; no sanitizer (like cargo fuzz --sanitizer=none). See docs/fuzzing.md.
set -euo pipefail
SELF=$(readlink -f "$0")
cd "$(dirname "$0")/../fuzz"
TRIPLE=$(rustc -vV | sed -n 's/^host: //p')
export CARGO_TARGET_DIR=${FUZZ_TARGET_DIR:-$PWD/target}
export RUSTFLAGS="--cfg fuzzing -Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares -Cllvm-args=-sanitizer-coverage-stack-depth"
BIN=$CARGO_TARGET_DIR/$TRIPLE/release
TARGETS=$(sed -n 's/^name = "\([a-z0-9_]*\)"$/\1/p' */Cargo.toml | grep -v '^fringecast')

build() { cargo build --release --target "$TRIPLE" --workspace ${CARGO_BUILD_JOBS:+-j "$CARGO_BUILD_JOBS"}; }

case "${1:-}" in
build) build ;;
run)
    t=$2
    secs=${3:-60}
    shift $(($# < 3 ? $# : 3))
    build
    mkdir -p "corpus/$t" "artifacts/$t"
    # a libFuzzer dictionary of the format's keys, where the target has one (fuzz/dicts/)
    [ -f "dicts/$t.dict" ] && set -- -dict="dicts/$t.dict" "$@"
    "$BIN/$t" -max_total_time="$secs" -rss_limit_mb=2048 -max_len=65536 -timeout=10 \
        -artifact_prefix="artifacts/$t/" -print_final_stats=1 "$@" "corpus/$t" ;;
merge)
    t=$2
    build
    tmp=$(mktemp -d)
    "$BIN/$t" -merge=1 -rss_limit_mb=2048 -timeout=10 "$tmp" "corpus/$t"
    rm -rf "corpus/$t" && mv "$tmp" "corpus/$t" ;;
corpus)
    build
    fail=0
    for t in $TARGETS; do
        dirs=("corpus/$t")
        [ -d "regressions/$t" ] && dirs+=("regressions/$t")
        if "$BIN/$t" -runs=0 -rss_limit_mb=2048 -timeout=10 "${dirs[@]}" >"/tmp/fuzz-$t.log" 2>&1; then
            echo "ok   $t ($(grep -o 'INITED.*' "/tmp/fuzz-$t.log" | head -1))"
        else
            echo "FAIL $t"; tail -30 "/tmp/fuzz-$t.log"; fail=1
        fi
    done
    exit $fail ;;
*) sed -n '2,10p' "$SELF"; exit 2 ;;
esac
