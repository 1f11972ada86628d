#!/usr/bin/env python3
"""`Sensor.process` at 640×480 from Python, for BENCHMARKS.md: ms per frame over the virtual
rig's bust frame (six 8-bit images; the frame `fringecast bench` times), median and fastest of
REPS calls, two ways: new output arrays per call, and `out=` (the arrays of one Frame reused).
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


print(json.dumps({
    "new_arrays": timed(lambda: sensor.process(images)),
    "out": timed(lambda: sensor.process(images, out=frame)),
    "reps": reps,
}))
