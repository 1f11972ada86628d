#!/usr/bin/env bash
# The demo: the virtual rig end to end. Installs what is missing, builds the browser viewer and
# fringecast in release mode (the viewer is embedded in the binary) and runs `fringecast demo`,
# which serves on 127.0.0.1 and prints the URL to open.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/install-deps.sh
bash scripts/build-web.sh
cargo build --release --locked -p fringecast
exec target/release/fringecast demo "$@"
