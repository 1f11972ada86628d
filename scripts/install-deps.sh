#!/usr/bin/env bash
# Installs what fringecast needs on Debian 12, idempotently: the C libraries behind the FFmpeg
# (video) and OpenCV (calibration) bindings, clang for bindgen, ffmpeg/ffprobe for tests,
# Chromium and WebKitGTK (with GStreamer's H.264 decoders) for the browser tests, Xvfb and the X client libraries that the projector window
# loads at run time (winit, softbuffer; tested under Xvfb), and Node.js + npm (Debian's, ≥ 18)
# for the browser viewer's build and tests when no `node` is on the PATH, python3-venv for the
# Python package's tests. Safe to run again: it only installs what is missing.
set -euo pipefail

PKGS=(
  pkg-config clang libclang-dev
  ffmpeg libavcodec-dev libavformat-dev libavutil-dev libswscale-dev libavfilter-dev
  libavdevice-dev libswresample-dev libx264-dev
  libopencv-dev
  chromium fonts-liberation
  xvfb libx11-6 libx11-xcb1 libxcb1 libxcursor1 libxi6 libxrandr2 libxkbcommon0 libxkbcommon-x11-0
  # Cameras (crates/rig): Aravis for GenICam cameras and its fake GigE Vision camera for the
  # tests (aravis-0.8.pc needs libusb-1.0.pc, which libaravis-dev does not pull in); Xvfb and
  # xsetroot for the x11grab camera test.
  libaravis-dev libusb-1.0-0-dev aravis-tools
  x11-xserver-utils
  # WebKit for the browser tests (tests-browser/lib/webkit.mjs): WebKitGTK's MiniBrowser driven by
  # WebKitWebDriver under Xvfb; WebKitGTK decodes video through GStreamer, so H.264 for WebCodecs
  # and MSE needs the libav decoders and the parsers in plugins-bad.
  webkit2gtk-driver gstreamer1.0-libav gstreamer1.0-plugins-bad
  # The Python package's tests (scripts/test-python.sh): a fresh venv.
  python3-venv python3-pip
  # A real HTTP cache in front of the server (crates/cli/tests/nginx.rs, deploy/nginx/).
  nginx-light
)
# Node.js: keep one that is already installed (e.g. a newer NodeSource build).
if ! command -v node >/dev/null 2>&1; then PKGS+=(nodejs); fi
if ! command -v npm >/dev/null 2>&1; then PKGS+=(npm); fi

missing=()
for p in "${PKGS[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -gt 0 ]; then
  echo "install-deps: installing ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
