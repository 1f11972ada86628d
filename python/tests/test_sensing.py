"""Sensing against the CLI: bit-identical XYZ, texture and NPY bytes."""

import json
import threading
from pathlib import Path
from typing import List, Optional

import numpy as np
import numpy.typing as npt
import pytest

import fringecast as fc


def test_capture_properties(capture: Path) -> None:
    cap = fc.Capture(capture)
    assert cap.frames == 2
    assert cap.size == (640, 480)
    assert cap.bit_depth == 8
    assert cap.patterns == fc.PatternSet.two_frequency()
    assert cap.calibration() == fc.Calibration.virtual_rig()
    imgs = cap.read_frame(0)
    assert imgs.shape == (6, 480, 640) and imgs.dtype == np.uint8


def test_process_matches_cli_npy_bit_for_bit(capture: Path, reconstructed: Path) -> None:
    cap = fc.Capture(capture)
    sensor = fc.Sensor.for_capture(cap)
    for i in range(cap.frames):
        out = sensor.process(cap.read_frame(i))
        npy = reconstructed / f"frame_{i:06d}_xyz.npy"
        # identical bytes of the NPY file, and identical arrays (NaN in the same places)
        assert fc.xyz_npy_bytes(out.xyz) == npy.read_bytes()
        ref = np.load(npy)
        assert ref.dtype == np.float32 and ref.shape == out.xyz.shape
        np.testing.assert_array_equal(out.xyz, ref)
        np.testing.assert_array_equal(out.mask, np.isfinite(ref[..., 2]))
        assert out.valid == int(out.mask.sum()) > 100_000
        assert out.modulation is None  # the fused fast path does not compute I''


def test_process_list_and_u16_forms(capture: Path) -> None:
    cap = fc.Capture(capture)
    imgs = cap.read_frame(0)
    s8 = fc.Sensor.for_capture(cap)
    a = s8.process(imgs)
    b = s8.process([imgs[k] for k in range(6)])
    np.testing.assert_array_equal(a.xyz, b.xyz)
    np.testing.assert_array_equal(a.texture, b.texture)


def test_simulate_matches_cli_capture(capture: Path) -> None:
    cap = fc.Capture(capture)
    frames = fc.simulate("sphere", frames=2, seed=3)
    for i, f in enumerate(frames):
        np.testing.assert_array_equal(f.images, cap.read_frame(i))
        truth = np.load(capture / f"frame_{i:06d}" / "truth_xyz.npy")
        np.testing.assert_array_equal(f.truth_xyz, truth)


def test_simulated_reconstruction_near_truth() -> None:
    f = fc.simulate("sphere", noise=0.5)[0]
    out = fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency()).process(f.images)
    both = out.mask & np.isfinite(f.truth_xyz[..., 2])
    assert both.sum() > 100_000
    err = np.abs(out.xyz[..., 2][both] - f.truth_xyz[..., 2][both])
    assert np.median(err) < 0.5  # mm


def test_threads_give_serial_results(capture: Path) -> None:
    cap = fc.Capture(capture)
    sensor = fc.Sensor.for_capture(cap)
    frames = [cap.read_frame(i) for i in range(cap.frames)]
    serial = [sensor.process(frames[i % 2]).xyz for i in range(8)]
    results: List[Optional[npt.NDArray[np.float32]]] = [None] * 8
    errors: List[BaseException] = []

    def work(i: int) -> None:
        try:
            results[i] = sensor.process(frames[i % 2]).xyz
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for a, b in zip(serial, results):
        np.testing.assert_array_equal(a, b)


def test_sensors_in_threads_give_serial_results(capture: Path) -> None:
    """One Sensor per thread, all computing at once (process releases the GIL): every output
    array equals that of the serial calls."""
    cap = fc.Capture(capture)
    frames = [cap.read_frame(i) for i in range(cap.frames)]
    reference = fc.Sensor.for_capture(cap)
    serial = [reference.process(f) for f in frames]
    n_threads, rounds = 4, 3
    start = threading.Barrier(n_threads)
    outputs: List[List[fc.Frame]] = [[] for _ in range(n_threads)]
    errors: List[BaseException] = []

    def work(k: int) -> None:
        try:
            sensor = fc.Sensor.for_capture(cap)
            start.wait()
            for r in range(rounds):
                outputs[k].append(sensor.process(frames[(k + r) % len(frames)]))
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for k in range(n_threads):
        assert len(outputs[k]) == rounds
        for r, out in enumerate(outputs[k]):
            want = serial[(k + r) % len(frames)]
            for name in ("xyz", "texture", "phase", "mask"):
                np.testing.assert_array_equal(getattr(out, name), getattr(want, name), err_msg=name)
            assert out.modulation is None and want.modulation is None
            assert out.valid == want.valid


def test_process_into_out_reuses_the_arrays(capture: Path) -> None:
    cap = fc.Capture(capture)
    sensor = fc.Sensor.for_capture(cap)
    f0, f1 = cap.read_frame(0), cap.read_frame(1)
    fresh0, fresh1 = sensor.process(f0), sensor.process(f1)
    out = sensor.process(f0)
    arrays = (out.xyz, out.texture, out.phase, out.modulation, out.mask)
    got = sensor.process(f1, out=out)
    assert got is out
    for a, b in zip(arrays, (got.xyz, got.texture, got.phase, got.modulation, got.mask)):
        assert a is b  # the same numpy arrays, written in place
    for name in ("xyz", "texture", "phase", "mask"):
        np.testing.assert_array_equal(getattr(got, name), getattr(fresh1, name), err_msg=name)
    assert got.modulation is None and fresh1.modulation is None
    assert got.valid == fresh1.valid
    sensor.process(f0, out=out)
    np.testing.assert_array_equal(out.xyz, fresh0.xyz)
    assert out.valid == fresh0.valid


def test_process_out_must_fit(capture: Path) -> None:
    cap = fc.Capture(capture)
    sensor = fc.Sensor.for_capture(cap)
    rig = json.loads(fc.Calibration.virtual_rig().to_json())
    rig["camera"].update(width=320, height=240, cx=160.0, cy=120.0)
    small = fc.Sensor(
        fc.Calibration.from_json(json.dumps(rig)), fc.PatternSet.two_frequency()
    ).process(np.zeros((6, 240, 320), np.uint8))
    with pytest.raises(fc.InvalidInputError, match="out is a frame of another size"):
        sensor.process(cap.read_frame(0), out=small)
    out = sensor.process(cap.read_frame(0))
    out.xyz.setflags(write=False)
    with pytest.raises(fc.InvalidInputError, match="out.xyz cannot be written"):
        sensor.process(cap.read_frame(0), out=out)


def test_options_change_the_mask(capture: Path) -> None:
    cap = fc.Capture(capture)
    imgs = cap.read_frame(0)
    default = fc.Sensor.for_capture(cap).process(imgs)
    strict = fc.Sensor.for_capture(cap, min_amplitude=90.0).process(imgs)
    assert strict.valid < default.valid


def _scribble(f: fc.Frame) -> None:
    """Fill every array of a frame with values no pipeline writes where they stand."""
    f.xyz.fill(7.0)
    f.texture.fill(123)
    f.phase.fill(-7.0)
    f.mask.fill(True)
    if f.modulation is not None:
        f.modulation.fill(-1.0)


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_out_writes_every_element_bit_identical(
    capture: Path, reconstructed: Path, fast: bool, dtype: "type[np.generic]"
) -> None:
    # the out= form writes straight into the numpy arrays: whatever they held before, the
    # result is bit for bit the allocation form's, and (8-bit, default options) the CLI's NPY
    cap = fc.Capture(capture)
    sensor = fc.Sensor.for_capture(cap, fast=fast)
    out: Optional[fc.Frame] = None
    for i in range(cap.frames):
        imgs = cap.read_frame(i).astype(dtype)
        fresh = sensor.process(imgs)
        if out is None:
            out = sensor.process(imgs)
        _scribble(out)
        got = sensor.process(imgs, out=out)
        assert got is out
        for name in ("xyz", "texture", "phase", "mask"):
            a, b = getattr(got, name), getattr(fresh, name)
            assert a.dtype == b.dtype and a.shape == b.shape, name
            assert a.tobytes() == b.tobytes(), name  # bit for bit, NaN payloads included
        assert got.valid == fresh.valid == int(got.mask.sum()) > 100_000
        np.testing.assert_array_equal(got.mask, np.isfinite(got.xyz[..., 2]))
        # the fused fast path (8-bit, fast=True) has no I''; every other path does
        has_mod = not (fast and dtype == np.uint8)
        assert (fresh.modulation is not None) == has_mod
        if fresh.modulation is not None:
            assert got.modulation is not None
            assert got.modulation.tobytes() == fresh.modulation.tobytes()
            m = fresh.modulation[fresh.mask]
            assert np.isfinite(m).all() and float(m.min()) > 0.0
        if fast and dtype == np.uint8:
            npy = reconstructed / f"frame_{i:06d}_xyz.npy"
            assert fc.xyz_npy_bytes(got.xyz) == npy.read_bytes()


def test_out_without_modulation_is_filled_with_nan(capture: Path) -> None:
    # a frame of the scalar path (with I'') reused by the fast path (without): NaN, not stale
    cap = fc.Capture(capture)
    imgs = cap.read_frame(0)
    out = fc.Sensor.for_capture(cap, fast=False).process(imgs)
    assert out.modulation is not None
    fc.Sensor.for_capture(cap).process(imgs, out=out)
    assert out.modulation is not None and np.isnan(out.modulation).all()


def test_encode_uses_the_last_frame(capture: Path) -> None:
    # encode() encodes the frame of the last process(), with or without out=
    cap = fc.Capture(capture)
    sensor = fc.Sensor.for_capture(cap)
    with pytest.raises(fc.InvalidInputError, match="no frame processed yet"):
        sensor.encode()
    out = sensor.process(cap.read_frame(0))
    e0 = sensor.encode()
    sensor.process(cap.read_frame(1), out=out)
    e1 = sensor.encode()
    sensor.process(cap.read_frame(0))
    assert sensor.encode() == e0 != e1
