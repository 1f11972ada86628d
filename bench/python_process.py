#!/usr/bin/env python3
"""`Sensor.process` at 640×480 from Python, for BENCHMARKS.md: ms per frame over the virtual
rig's bust frame (six 8-bit images; the frame `fringecast bench` times), median and fastest of
REPS calls, three ways: new output arrays per call; `out=` (the arrays of one Frame reused);
and `out=` alternating call by call with the Rust pipeline timed inside the extension
(`Sensor._time_native`).
Run it next to `fringecast bench --threads N --only fused` (the Rust figure) in one session.

    python bench/python_process.py [REPS]   (fringecast installed, e.g. by scripts/test-python.sh)
"""

import json
import sys
import time

import fringecast as fc

reps = int(sys.argv[1]) if len(sys.argv) > 1 else 300
images = fc.simulate("bust")[0].images
sensor = fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency())
frame = sensor.process(images)


def timed(call: "object") -> "dict[str, float]":
    for _ in range(20):
        call()  # type: ignore[operator]
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        call()  # type: ignore[operator]
        times.append(time.perf_counter() - t)
    times.sort()
    return {"ms_median": 1e3 * times[len(times) // 2], "ms_min": 1e3 * times[0]}


def paired() -> "dict[str, float]":
    # call by call: the Rust pipeline timed inside the extension (Sensor._time_native: process
    # into a Rust-owned frame, what fast_path_loop times), then process(out=) timed from Python,
    # alternating, so that both see the same moments of a loaded machine
    for _ in range(20):
        sensor._time_native(images)
        sensor.process(images, out=frame)
    rust, py = [], []
    for _ in range(reps):
        rust.append(sensor._time_native(images))
        t = time.perf_counter()
        sensor.process(images, out=frame)
        py.append(time.perf_counter() - t)
    rust.sort()
    py.sort()
    m = len(py) // 2
    return {"rust_ms_median": 1e3 * rust[m], "rust_ms_min": 1e3 * rust[0],
            "py_ms_median": 1e3 * py[m], "py_ms_min": 1e3 * py[0]}


print(json.dumps({
    "new_arrays": timed(lambda: sensor.process(images)),
    "out": timed(lambda: sensor.process(images, out=frame)),
    "paired": paired(),
    "reps": reps,
}))
