#!/usr/bin/env bash
# The live rig's closed loop on Xvfb + x11grab (no optics; camera pixel = projector pixel):
# pattern-to-frame latency (sync-test), sustained 3D frame rate and CPU per 3D frame (capture,
# then serve for SECONDS). Writes into a temporary folder; prints the figures of BENCHMARKS.md.
#   scripts/bench-live.sh [FRAMES=100] [SECONDS=20]
set -euo pipefail
FRAMES=${1:-100}
SECONDS_SERVE=${2:-20}
FC=${FC:-target/release/fringecast}
[ -x "$FC" ] || FC=target/debug/fringecast
W=256 H=192 N=${DISPLAY_N:-947}
T=$(mktemp -d)
Xvfb :$N -screen 0 ${W}x${H}x24 -nolisten tcp -noreset >/dev/null 2>&1 &
XPID=$!
trap 'kill $XPID 2>/dev/null; rm -rf "$T"' EXIT
while [ ! -e /tmp/.X11-unix/X$N ]; do sleep 0.1; done
"$FC" simulate --scene sphere --frames 1 --out "$T/sim" >/dev/null 2>&1
python3 - "$T" "$W" "$H" <<'PY'
import json, sys
t, w, h = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
c = json.load(open(f"{t}/sim/rig.json"))
# camera and projector scaled to the screen (same field of view, principal point in the same
# place): camera pixel = projector pixel
for p in (c["camera"], c["projector"]):
    sx, sy = w / p["width"], h / p["height"]
    p["cx"], p["cy"] = (p["cx"] + 0.5) * sx - 0.5, (p["cy"] + 0.5) * sy - 0.5
    p["fx"], p["fy"] = p["fx"] * sx, p["fy"] * sx
    p["width"], p["height"] = w, h
json.dump(c, open(f"{t}/calibration.json", "w"))
PY
rig() {
cat > "$T/rig.toml" <<EOF
calibration = "calibration.json"
periods = [16.0, 256.0]
[projector]
kind = "window"
display = ":$N"
levels = [8, 247]
[camera]
kind = "ffmpeg"
format = "x11grab"
url = ":$N.0+0,0"
trigger = "software"
options = { video_size = "${W}x${H}", framerate = "120", draw_mouse = "0" }
[sync]
mode = "software"
settle_ms = $1
EOF
}
rig 30
echo "== sync-test"
"$FC" sync-test --rig "$T/rig.toml" --rounds 20 --hold-ms 200 --json "$T/st.json" 2>/dev/null
SETTLE=$(python3 -c "import json;print(round(max(10,json.load(open('$T/st.json'))['suggested_settle_ms'])*1.5,1))")
rig "$SETTLE"
echo "== capture --frames $FRAMES (settle_ms = $SETTLE)"
/usr/bin/time -f "capture: %e s wall, %U s user, %S s sys" \
  "$FC" capture --rig "$T/rig.toml" --frames "$FRAMES" --out "$T/cap" 2>&1 | grep -v WARN || true
python3 - "$T" "$FRAMES" <<'PY'
import json, sys
t, n = sys.argv[1], int(sys.argv[2])
m = json.load(open(f"{t}/cap/capture.json")); s = json.load(open(f"{t}/cap/sync.json"))
lat = [l for e in s["sequences"] if e["outcome"] == "good" for l in e["latency_ms"]]
lat.sort()
print(f"3D frame rate {m['frame_rate']:.2f}/s; presented→received p50 {lat[len(lat)//2]:.1f} ms; stats {s['stats']}")
PY
echo "== serve --source live: for $SECONDS_SERVE s"
"$FC" serve --listen 127.0.0.1:0 --video png --source "live:$T/rig.toml" > "$T/serve.out" 2>"$T/serve.err" &
SP=$!
for _ in $(seq 300); do grep -q http "$T/serve.out" 2>/dev/null && break; kill -0 $SP 2>/dev/null || { cat "$T/serve.err"; exit 1; }; sleep 0.2; done
ADDR=$(sed -n 's|.*http://\([^/]*\)/.*|\1|p' "$T/serve.out")
sleep 3
c0=$(curl -s "http://$ADDR/metrics" | awk '/^fringecast_frames_sensed_total/{s+=$2} END{print s}')
j0=$(awk '{print $14+$15}' /proc/$SP/stat)
sleep "$SECONDS_SERVE"
c1=$(curl -s "http://$ADDR/metrics" | awk '/^fringecast_frames_sensed_total/{s+=$2} END{print s}')
j1=$(awk '{print $14+$15}' /proc/$SP/stat)
kill $SP; wait $SP 2>/dev/null || true
python3 -c "
f=$c1-$c0; cpu=($j1-$j0)/$(getconf CLK_TCK)
print(f'serve: {f:.0f} 3D frames in $SECONDS_SERVE s = {f/$SECONDS_SERVE:.2f}/s, CPU {cpu:.2f} s = {1e3*cpu/max(f,1):.1f} ms per 3D frame')"
