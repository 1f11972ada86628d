#!/usr/bin/env bash
# The Python package's tests: build python/ (maturin, PEP 517) into a fresh virtual
# environment, run its pytest suite (against the CLI in target/debug, see
# python/tests/conftest.py) and `mypy --strict` on the examples and the tests' stubs use.
#
# FRINGECAST_PY_VENV: where to make the venv (default: a fresh temporary folder, removed after).
# FRINGECAST_PY_PROFILE: the Cargo profile of the extension (default: dev, which reuses the
# workspace build of `cargo test`; `pip install ./python` on its own builds release).
set -euo pipefail
cd "$(dirname "$0")/.."

venv="${FRINGECAST_PY_VENV:-}"
if [ -z "$venv" ]; then
  venv="$(mktemp -d)/venv"
  trap 'rm -rf "$(dirname "$venv")"' EXIT
fi
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --upgrade pip
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
MATURIN_PEP517_ARGS="--profile ${FRINGECAST_PY_PROFILE:-dev}" \
  "$venv/bin/pip" install --quiet "./python[test]"

# pytest exits 5 when it collects no tests: that is a failure here too (the suite went missing).
# `bin/pytest`, not `python -m pytest`: the latter puts python/ on sys.path, and its source
# folder fringecast/ (without the built extension) would shadow the installed package.
set +e
(cd python && "$venv/bin/pytest" -q tests)
rc=$?
set -e
if [ "$rc" = 5 ]; then
  echo "test-python.sh: pytest collected no tests" >&2
  exit 1
elif [ "$rc" != 0 ]; then
  exit "$rc"
fi
(cd python && "$venv/bin/python" -m mypy --strict examples)
