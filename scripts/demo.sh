#!/usr/bin/env bash
# The demo: the virtual rig end to end. Installs what is missing, builds fringecast in release
# mode and runs `fringecast demo`, which serves on 127.0.0.1 and prints the URL to open.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/install-deps.sh
cargo build --release --locked -p fringecast
exec target/release/fringecast demo "$@"
