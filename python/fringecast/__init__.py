"""fringecast from Python: calibrations, pattern sets, capture folders, 3D sensing, the
virtual rig, the phase-encoded frame codec, recordings and live streams, on numpy arrays.

Quick start (no hardware needed)::

    import fringecast as fc
    frame = fc.simulate("sphere")[0]
    sensor = fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency())
    out = sensor.process(frame.images)   # out.xyz: (H, W, 3) float32 mm, NaN invalid

See docs/python.md in the repository.
"""

from ._errors import FileError, FringecastError, InvalidInputError, StreamError, StreamTimeout
from ._native import (
    HAS_OPENCV,
    HAS_VIDEO,
    Calibration,
    Capture,
    Frame,
    PatternSet,
    Sensor,
    SimFrame,
    decode_correspondence,
    decode_frame,
    read_xyz_npy,
    simulate,
    xyz_npy_bytes,
)

if HAS_VIDEO:  # built with the `video` feature (the default): FFmpeg-backed
    from ._native import Live, Video

__all__ = [
    "Calibration",
    "Capture",
    "FileError",
    "Frame",
    "FringecastError",
    "HAS_OPENCV",
    "HAS_VIDEO",
    "InvalidInputError",
    "Live",
    "PatternSet",
    "Sensor",
    "SimFrame",
    "StreamError",
    "StreamTimeout",
    "Video",
    "decode_correspondence",
    "decode_frame",
    "read_xyz_npy",
    "simulate",
    "xyz_npy_bytes",
]
