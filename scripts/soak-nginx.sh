#!/usr/bin/env bash
# HLS clients through a caching nginx (deploy/nginx/) in front of `fringecast serve`, on
# loopback: `fringecast soak --hls-base` against nginx, the origin's request counts from its
# /metrics, and the CPU time and memory of the origin and of nginx (master + workers) from /proc.
# Usage: scripts/soak-nginx.sh [CLIENTS [SECONDS [FRINGECAST_BINARY]]]
set -euo pipefail
CLIENTS=${1:-300}
SECONDS_=${2:-600}
FC=${3:-target/debug/fringecast}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
TMP=$(mktemp -d)
ORIGIN_PORT=${ORIGIN_PORT:-18080}
NGINX_PORT=${NGINX_PORT:-18081}
trap 'kill $NGX $ORG 2>/dev/null || true; rm -rf "$TMP"' EXIT
"$FC" serve --listen 127.0.0.1:$ORIGIN_PORT --source sim:bust --hls-dir "$TMP/published" >"$TMP/origin.log" 2>&1 &
ORG=$!
mkdir -p "$TMP/nginx"
{ echo "user root;"; sed -e "s#@PREFIX@#$TMP/nginx#g" -e "s#@LISTEN@#127.0.0.1:$NGINX_PORT#g" \
  -e "s#@ORIGIN@#127.0.0.1:$ORIGIN_PORT#g" -e "s#@HLS_DIR@#$TMP/published#g" \
  "$ROOT/deploy/nginx/fringecast-cache.conf.template"; } >"$TMP/nginx/nginx.conf"
nginx -p "$TMP/nginx" -c "$TMP/nginx/nginx.conf" -g 'daemon off;' &
NGX=$!
until curl -sf "http://127.0.0.1:$NGINX_PORT/hls/bust/index.m3u8" >/dev/null; do sleep 1; done
cpu() { # utime+stime (s) of the given pids and their children
  local t=0; for p in "$@"; do for q in $p $(pgrep -P "$p" || true); do
    t=$(awk -v t="$t" '{print t + ($14 + $15) / 100}' "/proc/$q/stat"); done; done; echo "$t"; }
rss() { local m=0; for p in "$@"; do for q in $p $(pgrep -P "$p" || true); do
    m=$(awk -v m="$m" '/VmRSS/ {print m + $2 / 1024}' "/proc/$q/status"); done; done; echo "$m"; }
O0=$(cpu $ORG); N0=$(cpu $NGX); L0=$(cut -d' ' -f1 /proc/loadavg)
( omax=0; nmax=0; while sleep 5; do o=$(rss $ORG); n=$(rss $NGX)
    omax=$(echo "$o $omax" | awk '{print ($1>$2)?$1:$2}'); nmax=$(echo "$n $nmax" | awk '{print ($1>$2)?$1:$2}')
    echo "$omax $nmax" >"$TMP/rssmax"; done ) &
SAMPLER=$!
"$FC" soak --hls-base "http://127.0.0.1:$NGINX_PORT/hls/bust/" --origin "http://127.0.0.1:$ORIGIN_PORT" \
  --hls-clients "$CLIENTS" --seconds "$SECONDS_" >"$TMP/report.json"
kill $SAMPLER 2>/dev/null || true
O1=$(cpu $ORG); N1=$(cpu $NGX); L1=$(cut -d' ' -f1 /proc/loadavg)
cat "$TMP/report.json"
read -r OMAX NMAX <"$TMP/rssmax" || { OMAX=?; NMAX=?; }
echo "origin: CPU $(echo "$O1 $O0 $SECONDS_" | awk '{printf "%.1f s (%.2f cores)", $1-$2, ($1-$2)/$3}'), RSS max ${OMAX} MiB"
echo "nginx:  CPU $(echo "$N1 $N0 $SECONDS_" | awk '{printf "%.1f s (%.2f cores)", $1-$2, ($1-$2)/$3}'), RSS max ${NMAX} MiB (master + workers)"
echo "load average (1 min) at start/end: $L0 / $L1 on $(nproc) cores"
