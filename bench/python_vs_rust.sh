#!/usr/bin/env bash
# `sensor.process` at 640×480 from Python against the Rust fused fast path, release builds,
# in interleaved rounds on one machine (its speed moves within minutes: compare within a
# round), 2 rayon threads each; then the numpy pipeline of bench/numpy_pipeline.py once.
#
#   bench/python_vs_rust.sh PYTHON [ROUNDS] [REPS]
#
# PYTHON: an interpreter with the release wheel installed, e.g.
#   python3 -m venv /tmp/rel && /tmp/rel/bin/pip install numpy ./python
#   (`MATURIN_PEP517_ARGS="--no-default-features"` is enough: sensing needs neither FFmpeg
#   nor OpenCV)
# The Rust figure: crates/geometry/examples/fast_path_loop.rs (the bust frame, the same
# SensorConfig as Sensor's defaults, `Reconstructor::process` into a reused Frame3d):
#   cargo build --release --locked -p fringecast-geometry --example fast_path_loop
# The numpy figure: `fringecast bench --only fused --numpy` (any profile of the CLI: only its
# numpy row is used; FRINGECAST_BIN names it, default target/debug/fringecast).
set -euo pipefail
cd "$(dirname "$0")/.."
py="${1:?usage: bench/python_vs_rust.sh PYTHON [ROUNDS] [REPS]}"
rounds="${2:-5}"
reps="${3:-300}"
export RAYON_NUM_THREADS=2
rust="${CARGO_TARGET_DIR:-target}/release/examples/fast_path_loop"
[ -x "$rust" ] || { echo "build $rust first (see above)" >&2; exit 1; }
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
for r in $(seq 1 "$rounds"); do
  # fast_path_loop prints "N frames of 640×480: median A ms, p10 B ms, fastest C ms"
  rs="$("$rust" "$reps")"
  ps="$("$py" bench/python_process.py "$reps")"
  rm="$(sed -E 's/.*median ([0-9.]+) ms.*/\1/' <<<"$rs")"
  rf="$(sed -E 's/.*fastest ([0-9.]+) ms.*/\1/' <<<"$rs")"
  echo "$rm $rf $ps" >>"$log"
  "$py" - "$r" "$rm" "$rf" "$ps" <<'EOF'
import json, sys
r, rm, rf, p = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), json.loads(sys.argv[4])
n, o = p["new_arrays"], p["out"]
print(f"round {r}: rust median {rm:.3f} (fastest {rf:.3f}) ms | python new arrays "
      f"{n['ms_median']:.3f} ({n['ms_min']:.3f}) ms = {n['ms_median'] / rm:.3f}x "
      f"({n['ms_min'] / rf:.3f}x) | python out= {o['ms_median']:.3f} ({o['ms_min']:.3f}) ms "
      f"= {o['ms_median'] / rm:.3f}x ({o['ms_min'] / rf:.3f}x)")
q = p["paired"]
print(f"  paired call by call: rust in the extension {q['rust_ms_median']:.3f} "
      f"({q['rust_ms_min']:.3f}) ms | python out= {q['py_ms_median']:.3f} ({q['py_ms_min']:.3f}) "
      f"ms = {q['py_ms_median'] / q['rust_ms_median']:.3f}x ({q['py_ms_min'] / q['rust_ms_min']:.3f}x)")
EOF
done
# over all rounds: the median of the per-round ratios, and the fastest repeat of any round
# on each side (the least disturbed figures) against each other
"$py" - "$log" <<'EOF'
import json, statistics, sys
rows = [(float(a), float(b), json.loads(c)) for a, b, c in
        (line.split(" ", 2) for line in open(sys.argv[1]) if line.strip())]
rmin = min(r[1] for r in rows)
q = [r[2]["paired"] for r in rows]
print(f"{len(rows)} rounds, paired call by call: median of the per-round ratios "
      f"{statistics.median(x['py_ms_median'] / x['rust_ms_median'] for x in q):.3f}x (medians), "
      f"{statistics.median(x['py_ms_min'] / x['rust_ms_min'] for x in q):.3f}x (fastest); "
      f"fastest of all rounds {min(x['py_ms_min'] for x in q):.3f} ms against "
      f"{min(x['rust_ms_min'] for x in q):.3f} ms")
for k in ("new_arrays", "out"):
    med = statistics.median(r[2][k]["ms_median"] / r[0] for r in rows)
    fast = statistics.median(r[2][k]["ms_min"] / r[1] for r in rows)
    best = min(r[2][k]["ms_min"] for r in rows)
    print(f"{len(rows)} rounds, python {k}: median of the per-round ratios {med:.3f}x (medians), "
          f"{fast:.3f}x (fastest repeats); fastest of all rounds {best:.3f} ms against "
          f"Rust {rmin:.3f} ms = {best / rmin:.3f}x")
EOF
bin="${FRINGECAST_BIN:-target/debug/fringecast}"
if [ -x "$bin" ]; then
  FRINGECAST_PYTHON="$py" "$bin" bench --threads 2 --seconds 1 --only fused --numpy 2>&1 |
    grep -iE 'numpy|fused' || true
fi
