"""1000 frames through one Sensor do not grow resident memory."""

import sys

import numpy as np
import pytest

import fringecast as fc


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/statm")
def test_thousand_frames_flat_rss() -> None:
    images = fc.simulate("sphere")[0].images
    sensor = fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency())
    first = sensor.process(images)
    for _ in range(50):  # warm up the allocator
        sensor.process(images)
    before = rss_bytes()
    for _ in range(1000):
        out = sensor.process(images)
    after = rss_bytes()
    np.testing.assert_array_equal(out.xyz, first.xyz)
    # one frame's outputs are ~7 MB; a leak of anything per frame would show as gigabytes
    assert after - before < 32 << 20, f"RSS grew by {(after - before) >> 20} MiB over 1000 frames"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/statm")
def test_thousand_frames_into_one_out_flat_rss() -> None:
    images = fc.simulate("sphere")[0].images
    sensor = fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency())
    first = sensor.process(images)
    out = sensor.process(images)
    for _ in range(50):
        sensor.process(images, out=out)
    before = rss_bytes()
    for _ in range(1000):
        sensor.process(images, out=out)
    after = rss_bytes()
    np.testing.assert_array_equal(out.xyz, first.xyz)
    assert after - before < 8 << 20, f"RSS grew by {(after - before) >> 20} MiB over 1000 frames"
