#!/usr/bin/env bash
# Which functions, and crates, a fuzz run's new coverage is in (docs/fuzzing.md, session 13).
#   scripts/fuzz-pcs.sh LOG TARGET BASE [BINARY]
# LOG: the output of `scripts/fuzz.sh run TARGET SECONDS -print_pcs=1` (its NEW_PC lines);
# BASE: the target binary's load address in that run, hexadecimal, the first field of its first
# line in /proc/PID/maps while the fuzzer runs (libFuzzer without a sanitizer runtime prints the
# PCs unsymbolised, and the binary is position-independent). BINARY: the target binary that
# ran (default: the one fuzz.sh builds; a rebuild since the run replaces it: copy
# /proc/PID/exe while the fuzzer runs).
set -euo pipefail
log=$1 t=$2 base=$3
bin=${4:-"$(dirname "$0")/../fuzz/target/$(rustc -vV | sed -n 's/^host: //p')/release/$t"}
pcs=$(grep NEW_PC "$log" | awk '{print $2}' | while read -r a; do printf '0x%x\n' $((a - 0x$base)); done)
[ -n "$pcs" ] || { echo "fuzz-pcs.sh: no NEW_PC lines in $log" >&2; exit 1; }
# shellcheck disable=SC2086
fns=$(addr2line -f -C -e "$bin" $pcs | awk 'NR % 2 == 1')
echo "new PCs: $(printf '%s\n' "$fns" | wc -l)"
printf '%s\n' "$fns" | sed -E 's/^<//; s/^&mut //; s/^(\w+)::.*/\1/; s/^(\w+)( as |\[|<).*/\1/' | sort | uniq -c | sort -rn
echo "-- in fringecast's own functions (or generics over its types):"
printf '%s\n' "$fns" | grep fringecast | sort | uniq -c | sort -rn
