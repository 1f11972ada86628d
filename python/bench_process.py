#!/usr/bin/env python3
"""`Sensor.process` at 640×480 from Python, for BENCHMARKS.md: median ms per frame over the
virtual rig's sphere frame (six 8-bit images), the outputs copied into numpy arrays included.
Run it next to `fringecast bench --threads N` (the Rust figure) in the same session."""

import json
import sys
import time

import fringecast as fc

reps = int(sys.argv[1]) if len(sys.argv) > 1 else 200
images = fc.simulate("sphere")[0].images
sensor = fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency())
for _ in range(20):
    sensor.process(images)
times = []
for _ in range(reps):
    t = time.perf_counter()
    sensor.process(images)
    times.append(time.perf_counter() - t)
times.sort()
print(json.dumps({"ms_median": 1e3 * times[len(times) // 2], "ms_min": 1e3 * times[0], "reps": reps}))
