"""Shared fixtures: the fringecast CLI and a virtual-rig capture it made, so that every
function can be checked against the CLI on the same capture."""

import os
import shutil
import subprocess
from pathlib import Path
from typing import Dict

import pytest

REPO = Path(__file__).resolve().parents[2]


def cli_path() -> Path:
    """FRINGECAST_BIN, else the workspace's target/debug/fringecast, else `fringecast` on PATH."""
    env = os.environ.get("FRINGECAST_BIN")
    if env:
        return Path(env)
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    for profile in ("debug", "release"):
        p = target / profile / "fringecast"
        if p.is_file():
            return p
    which = shutil.which("fringecast")
    if which:
        return Path(which)
    pytest.skip("the fringecast CLI is not built (cargo build -p fringecast, or set FRINGECAST_BIN)")


def run_cli(*args: str) -> None:
    subprocess.run([str(cli_path()), *args], check=True, capture_output=True)


@pytest.fixture(scope="session")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A two-frame virtual-rig capture of the sphere (fringecast simulate)."""
    out = tmp_path_factory.mktemp("cap") / "sphere"
    run_cli("simulate", "--scene", "sphere", "--frames", "2", "--seed", "3", "--out", str(out))
    return out


@pytest.fixture(scope="session")
def reconstructed(capture: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`fringecast reconstruct --xyz` of the capture."""
    out = tmp_path_factory.mktemp("rec") / "rec"
    run_cli("reconstruct", str(capture), "--xyz", "--out", str(out))
    return out


@pytest.fixture(scope="session")
def encoded(capture: Path, tmp_path_factory: pytest.TempPathFactory) -> Dict[str, Path]:
    """`fringecast encode` of the capture, PNG and JPEG."""
    outs = {}
    for codec in ("png", "jpeg:90"):
        out = tmp_path_factory.mktemp("enc") / codec.replace(":", "_")
        run_cli("encode", str(capture), "--codec", codec, "--out", str(out))
        outs[codec] = out
    return outs
