"""The frame codec against `fringecast encode`: identical bytes; decode back to 3D."""

from pathlib import Path
from typing import Dict

import numpy as np
import pytest

import fringecast as fc


@pytest.mark.parametrize("codec,ext", [("png", "png"), ("jpeg:90", "jpg")])
def test_encode_matches_cli(capture: Path, encoded: Dict[str, Path], codec: str, ext: str) -> None:
    cap = fc.Capture(capture)
    sensor = fc.Sensor.for_capture(cap)
    for i in range(cap.frames):
        sensor.process(cap.read_frame(i))
        data = sensor.encode(container=codec)
        files = sorted(encoded[codec].glob(f"frame_{i:06d}*.{ext}"))
        assert files, sorted(p.name for p in encoded[codec].iterdir())
        assert data == files[0].read_bytes()


def test_decode_round_trip(capture: Path, reconstructed: Path) -> None:
    cap = fc.Capture(capture)
    sensor = fc.Sensor.for_capture(cap)
    out = sensor.process(cap.read_frame(0))
    back = fc.decode_frame(sensor.encode())
    assert back.xyz.shape == out.xyz.shape
    both = back.mask & out.mask
    assert both.sum() > 0.95 * out.mask.sum()
    err = np.abs(back.xyz[..., 2][both] - out.xyz[..., 2][both])
    assert np.percentile(err, 99) < 0.5  # mm: the PNG codec's quantisation
    # without an embedded calibration the caller gives it
    data = sensor.encode(embed_calibration=False)
    with pytest.raises(fc.InvalidInputError):
        fc.decode_frame(data)
    again = fc.decode_frame(data, cap.calibration())
    np.testing.assert_array_equal(again.xyz, back.xyz)
