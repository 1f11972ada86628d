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
# workspace enables on shared dependencies, so that after `cargo test --workspace` (same target
# dir, same dev profile) only pyo3, numpy and fringecast-py itself are compiled here. The check
# below warns when that drifts (the step still passes, but then rebuilds the compute crates).
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
phase() { echo "test-python.sh: $1 ($((SECONDS - start)) s)"; }

# Packages from PyPI only: no local wheel folders or extra indexes from the environment.
unset PIP_FIND_LINKS PIP_EXTRA_INDEX_URL PIP_NO_INDEX

features_drift() {
  local d
  d="$(mktemp -d)"
  if cargo tree --locked -p fringecast-py -e normal,build -f '{p}|{f}' --prefix none \
    --no-dedupe >"$d/py" 2>/dev/null &&
    cargo tree --locked --workspace -e normal,build,dev -f '{p}|{f}' --prefix none \
      --no-dedupe >"$d/ws" 2>/dev/null; then
    python3 - "$d/py" "$d/ws" <<'EOF'
import sys

def load(path):
    d = {}
    with open(path) as f:
        for line in f:
            if "|" not in line:
                continue
            pkg, feats = line.split("|", 1)
            pkg = pkg.replace(" (*)", "").strip()
            d.setdefault(pkg, set()).add(feats.replace(" (*)", "").strip())
    return d

py, ws = load(sys.argv[1]), load(sys.argv[2])
for pkg in sorted(py):
    # cargo tree lists a package once per feature set it is built with (host and target)
    if not py[pkg] <= ws.get(pkg, set()):
        print(f"  {pkg}: fringecast-py {sorted(py[pkg])}, workspace {sorted(ws.get(pkg, set()))}")
EOF
  fi
  rm -rf "$d"
}
drift="$(features_drift)"
if [ -n "$drift" ]; then
  echo "test-python.sh: warning: fringecast-py resolves other features than the workspace on" >&2
  echo "$drift" >&2
  echo "  so maturin rebuilds those crates and everything above them: add the workspace's" >&2
  echo "  features to python/Cargo.toml (see its comment)" >&2
fi

venv="${FRINGECAST_PY_VENV:-}"
if [ -z "$venv" ]; then
  venv="$(mktemp -d)/venv"
  trap 'rm -rf "$(dirname "$venv")"' EXIT
fi
python3 -m venv "$venv"
phase "venv made"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
MATURIN_PEP517_ARGS="--profile ${FRINGECAST_PY_PROFILE:-dev}" \
  "$venv/bin/pip" install --quiet "./python[test]"
phase "wheel built and installed"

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
