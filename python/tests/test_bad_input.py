"""Bad input raises FringecastError subclasses (ValueError / OSError) with clear messages."""

from pathlib import Path

import numpy as np
import pytest

import fringecast as fc


@pytest.fixture(scope="module")
def sensor() -> fc.Sensor:
    return fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency())


def test_wrong_dtype(sensor: fc.Sensor) -> None:
    with pytest.raises(fc.InvalidInputError, match="dtype is float32, expected uint8 or uint16"):
        sensor.process(np.zeros((6, 480, 640), np.float32))  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        sensor.process(np.zeros((6, 480, 640), np.int16))  # type: ignore[arg-type]


def test_wrong_shape(sensor: fc.Sensor) -> None:
    with pytest.raises(fc.InvalidInputError, match=r"5 images given, the pattern set has 6"):
        sensor.process(np.zeros((5, 480, 640), np.uint8))
    with pytest.raises(fc.InvalidInputError, match=r"images are 320×480, the sensor expects 640×480"):
        sensor.process(np.zeros((6, 480, 320), np.uint8))
    with pytest.raises(fc.InvalidInputError, match=r"expected an \(N, H, W\) array"):
        sensor.process(np.zeros((480, 640), np.uint8))
    with pytest.raises(fc.InvalidInputError, match="image 1 has shape"):
        sensor.process([np.zeros((480, 640), np.uint8), np.zeros((48, 64), np.uint8)])
    with pytest.raises(fc.InvalidInputError, match="the list is empty"):
        sensor.process([])
    with pytest.raises(fc.InvalidInputError, match="got str"):
        sensor.process(["no"])  # type: ignore[arg-type]


def test_non_contiguous(sensor: fc.Sensor) -> None:
    a = np.zeros((6, 640, 480), np.uint8).transpose(0, 2, 1)
    with pytest.raises(fc.InvalidInputError, match="not C-contiguous"):
        sensor.process(a)


def test_mixed_dtypes(sensor: fc.Sensor) -> None:
    imgs = [np.zeros((480, 640), np.uint8)] * 5 + [np.zeros((480, 640), np.uint16)]
    with pytest.raises(fc.InvalidInputError, match="mixed uint8 and uint16"):
        sensor.process(imgs)


def test_files(tmp_path: Path, capture: Path) -> None:
    with pytest.raises(fc.FileError):
        fc.Calibration.load(tmp_path / "missing.json")
    with pytest.raises(fc.FringecastError, match="not a directory"):
        fc.Capture(tmp_path / "nothing")
    good = (capture / "rig.json").read_bytes()
    (tmp_path / "trunc.json").write_bytes(good[: len(good) // 2])
    with pytest.raises(fc.InvalidInputError, match="trunc.json"):
        fc.Calibration.load(tmp_path / "trunc.json")
    npy = tmp_path / "t.npy"
    npy.write_bytes(fc.xyz_npy_bytes(np.zeros((4, 5, 3), np.float32))[:-7])
    with pytest.raises(fc.FringecastError):
        fc.read_xyz_npy(npy)


def test_truncated_frame_png(tmp_path: Path, capture: Path) -> None:
    import shutil

    cap_dir = tmp_path / "cap"
    shutil.copytree(capture, cap_dir)
    img = cap_dir / "frame_000000" / "img_00.png"
    img.write_bytes(img.read_bytes()[:200])
    with pytest.raises(fc.FringecastError, match="img_00.png"):
        fc.Capture(cap_dir).read_frame(0)
    with pytest.raises(fc.InvalidInputError, match="frame 5 does not exist"):
        fc.Capture(cap_dir).read_frame(5)


def test_bad_parameters() -> None:
    with pytest.raises(fc.InvalidInputError, match="axis"):
        fc.PatternSet.two_frequency(axis="z")
    with pytest.raises(fc.InvalidInputError, match="sphere, steps, bust|scene"):
        fc.simulate("teapot")
    with pytest.raises(fc.InvalidInputError, match="calibration JSON"):
        fc.Calibration.from_json("{")
    with pytest.raises(fc.InvalidInputError):
        fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency(), bit_depth=0)
    with pytest.raises(fc.InvalidInputError, match="no frame processed"):
        fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency()).encode()
    with pytest.raises(fc.InvalidInputError):
        fc.decode_frame(b"\x89PNG\r\n\x1a\n truncated")
