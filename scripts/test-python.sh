#!/usr/bin/env bash
# The Python package's tests: build python/ (maturin, PEP 517) into a fresh virtual
# environment, run its pytest suite (against the CLI in target/debug, see
# python/tests/conftest.py) and `mypy --strict` on the stubs, the examples and the tests
# (and mypy's stubtest of the stubs against the built extension).
#
# FRINGECAST_PY_VENV: where to make the venv (default: a fresh temporary folder, removed after).
# FRINGECAST_PY_PROFILE: the Cargo profile of the extension (default: dev, which reuses the
# workspace build of `cargo test`; `pip install ./python` on its own builds release).
#
# Build time: maturin builds the fringecast-py package alone, so Cargo resolves the features of
# its dependency graph alone. python/Cargo.toml enables the features that the rest of the
# workspace enables on shared dependencies (and its Rust test puts pyo3 and numpy into the
# workspace's test build), so that after `cargo test --workspace` (same target dir, dev
# profile) maturin compiles only fringecast-py itself. The step warns, naming the crates, when
# it compiled more (it still passes, but took minutes instead of seconds).
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
phase() { echo "test-python.sh: $1 ($((SECONDS - start)) s)"; }

# Packages from PyPI only: no local wheel folders or extra indexes from the environment.
unset PIP_FIND_LINKS PIP_EXTRA_INDEX_URL PIP_NO_INDEX

venv="${FRINGECAST_PY_VENV:-}"
if [ -z "$venv" ]; then
  venv="$(mktemp -d)/venv"
  trap 'rm -rf "$(dirname "$venv")"' EXIT
fi
python3 -m venv "$venv"
phase "venv made"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
profile="${FRINGECAST_PY_PROFILE:-dev}"
stamp="$(mktemp)"
MATURIN_PEP517_ARGS="--profile $profile" "$venv/bin/pip" install --quiet "./python[test]"
phase "wheel built and installed"
deps="$CARGO_TARGET_DIR/$([ "$profile" = dev ] && echo debug || echo "$profile")/deps"
# pyo3, pyo3-ffi and numpy are always compiled again (seconds): maturin points pyo3's build
# script at the venv's interpreter (PYO3_PYTHON), a new path each run
rebuilt="$({ find "$deps" -maxdepth 1 -name '*.rlib' -newer "$stamp" 2>/dev/null || true; } |
  sed -E 's|.*/lib([^/]*)-[0-9a-f]+\.rlib$|\1|' | { grep -vxE 'pyo3|pyo3_ffi|pyo3_macros|numpy' || true; } |
  sort -u | tr '\n' ' ')"
rm -f "$stamp"
if [ -n "$rebuilt" ] && [ "$profile" = dev ]; then
  echo "test-python.sh: warning: maturin compiled crates that cargo test --workspace had not:" >&2
  echo "  $rebuilt" >&2
  echo "  (their features differ from the workspace's: align them in python/Cargo.toml)" >&2
fi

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
phase "pytest passed"
# the stubs (fringecast/__init__.pyi), the examples and the tests
(cd python && "$venv/bin/python" -m mypy --strict fringecast examples tests)
# and the stubs against the installed extension (names, signatures, classes), run from inside
# the venv so that the source folder python/fringecast is not what gets imported
(cd "$venv" && "$venv/bin/python" -m mypy.stubtest fringecast)
phase "mypy --strict and stubtest passed"
