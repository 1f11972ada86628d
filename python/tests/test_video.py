"""MP4 recordings and HLS playlists against `fringecast decode`: identical NPY bytes."""

from pathlib import Path
from typing import List

import numpy as np
import pytest

import fringecast as fc
from conftest import run_cli

pytestmark = pytest.mark.skipif(not fc.HAS_VIDEO, reason="built without the video feature")


@pytest.fixture(scope="module")
def video(capture: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`fringecast encode --codec h264:lossless… --hls` of the capture: rec.mp4 and hls/."""
    out = tmp_path_factory.mktemp("vid") / "vid"
    run_cli("encode", str(capture), "--codec", "h264:lossless:keyint=4:preset=ultrafast",
            "--layout", "luma_tiles", "--hls", "--out", str(out))
    return out


def decoded_by_cli(src: Path, tmp: Path) -> List[bytes]:
    out = tmp / "dec"
    run_cli("decode", str(src), "--xyz", "--out", str(out))
    return [p.read_bytes() for p in sorted(out.glob("frame_*_xyz.npy"))]


@pytest.mark.parametrize("rel", ["rec.mp4", "hls/index.m3u8"])
def test_video_frames_match_cli(video: Path, tmp_path: Path, rel: str) -> None:
    want = decoded_by_cli(video / rel, tmp_path)
    assert len(want) == 2
    v = fc.Video(video / rel)
    assert v.size == (640, 480)
    if rel.endswith(".mp4"):
        assert v.frames == 2 and v.frame_rate is not None and v.frame_rate > 0
    frames = list(v)
    assert len(frames) == len(want)
    for f, npy in zip(frames, want):
        assert f.valid > 100_000
        assert fc.xyz_npy_bytes(f.xyz) == npy
        np.testing.assert_array_equal(f.mask, np.isfinite(f.xyz[..., 2]))
    assert list(v) == []  # exhausted


def test_video_matches_png_frames(video: Path, capture: Path) -> None:
    """Lossless H.264 decodes to the same 3D as the PNG frame of the same encoded image."""
    cap = fc.Capture(capture)
    sensor = fc.Sensor.for_capture(cap)
    for i, f in enumerate(fc.Video(video / "rec.mp4")):
        sensor.process(cap.read_frame(i))
        png = fc.decode_frame(sensor.encode("png", "luma_tiles"))
        np.testing.assert_array_equal(f.xyz, png.xyz)


def test_bad_video_files(video: Path, tmp_path: Path) -> None:
    data = (video / "rec.mp4").read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 3])
    with pytest.raises(fc.InvalidInputError):
        list(fc.Video(cut))
    with pytest.raises(fc.InvalidInputError, match=r"expected an \.mp4 recording or an \.m3u8"):
        fc.Video(tmp_path / "x.avi")
    with pytest.raises(fc.InvalidInputError, match="params is for HLS playlists"):
        fc.Video(video / "rec.mp4", params=video / "hls" / "init.json")
    (tmp_path / "index.m3u8").write_text((video / "hls" / "index.m3u8").read_text())
    with pytest.raises(fc.FileError, match="init.json"):
        fc.Video(tmp_path / "index.m3u8")
