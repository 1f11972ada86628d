"""Calibration and pattern sets: JSON round trips, arrays, and the CLI's projector images."""

import json
import struct
import zlib
from pathlib import Path

import numpy as np

import fringecast as fc
from conftest import run_cli


def test_calibration_round_trip(tmp_path: Path, capture: Path) -> None:
    c = fc.Calibration.load(capture / "rig.json")
    c.save(tmp_path / "calibration.json")
    assert (tmp_path / "calibration.json").read_bytes() == (capture / "rig.json").read_bytes()
    assert fc.Calibration.from_json(c.to_json()) == c
    assert c.camera_size == (640, 480) and c.projector_size == (1140, 912)
    k = c.camera_matrix
    raw = json.loads(c.to_json())
    assert k.shape == (3, 3) and k.dtype == np.float64
    assert k[0, 0] == raw["camera"]["fx"] and k[1, 2] == raw["camera"]["cy"] and k[2, 2] == 1.0
    r = c.rotation
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert c.translation.shape == (3,) and c.camera_distortion.shape == (5,)
    assert c.depth_range is not None and c.depth_range[0] < c.depth_range[1]


def _png_grey8(path: Path) -> np.ndarray:
    """A minimal PNG reader for 8-bit greyscale, non-interlaced (what the CLI writes)."""
    data = path.read_bytes()
    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, colour = struct.unpack(">IIBB", body[:10])
            assert (depth, colour) == (8, 0)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, w + 1)
    out = np.zeros((h, w), np.int32)
    prev = np.zeros(w, np.int32)
    for y in range(h):
        f, line = raw[y, 0], raw[y, 1:].astype(np.int32)
        cur = np.zeros(w, np.int32)
        if f == 0:
            cur = line
        elif f == 2:
            cur = (line + prev) & 255
        else:  # filters 1, 3, 4 need the left neighbour
            for x in range(w):
                a = cur[x - 1] if x else 0
                b = prev[x]
                c = prev[x - 1] if x else 0
                if f == 1:
                    p = a
                elif f == 3:
                    p = (a + b) // 2
                else:
                    pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                    p = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[x] = (line[x] + p) & 255
        out[y] = cur
        prev = cur
    return out.astype(np.uint8)


def test_patterns_match_cli(tmp_path: Path) -> None:
    out = tmp_path / "pat"
    run_cli("patterns", "--width", "120", "--height", "40", "--out", str(out))
    ps = fc.PatternSet.from_json((out / "patterns.json").read_text())
    assert ps == fc.PatternSet.two_frequency(120, 40)
    imgs = ps.render()
    assert imgs.shape == (6, 40, 120) and imgs.dtype == np.uint8
    for k in range(6):
        np.testing.assert_array_equal(imgs[k], _png_grey8(out / f"pat_{k:02d}.png"))


def test_pattern_set_json_round_trip() -> None:
    ps = fc.PatternSet.two_frequency(1140, 912, "y", 30.0, 400.0)
    assert fc.PatternSet.from_json(ps.to_json()) == ps
    assert ps.image_count == 6 and ps.projector_size == (1140, 912)


def test_decode_correspondence_of_projector_images() -> None:
    """Decoding the projector's own images (camera = projector) gives each pixel's centre."""
    w, h = 160, 96
    spec = {
        "projector_width": w,
        "projector_height": h,
        "groups": [
            {"kind": "gray_code", "axis": "x", "bits": 3, "cell_width": 20, "inverse": "interleaved"},
            {"kind": "phase_shift", "axis": "x", "period": 20, "steps": 4},
            {"kind": "white"},
            {"kind": "black"},
        ],
    }
    ps = fc.PatternSet.from_json(json.dumps(spec))
    imgs = ps.render()
    c = fc.decode_correspondence(imgs, ps)
    assert c.shape == (h, w, 2) and c.dtype == np.float32
    x = c[..., 0]
    ok = np.isfinite(x)
    # the projector images reach 255 at the fringe peaks (every 5th column of a 4-step,
    # period-20 set): those samples count as clipped, and with four steps the clipped one is
    # dropped and the phase taken from the other three, so every pixel decodes
    peaks = (imgs[6:10] == 255).any(axis=0)  # the phase-shift images (after 6 Gray-code)
    assert peaks.any()
    assert ok.all()
    cols = np.broadcast_to(np.arange(w, dtype=np.float32), (h, w))
    assert np.abs(x[ok] - cols[ok]).max() < 0.05
    assert np.isnan(c[..., 1]).all()  # the set does not encode y
