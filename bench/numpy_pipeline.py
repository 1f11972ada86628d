#!/usr/bin/env python3
"""The six-image sensing pipeline in straightforward vectorised numpy, for comparison with
`fringecast bench --numpy`: wrapped phase of both three-step groups, mask, Φmin-constrained
low-frequency phase, fringe order by rounding, 3×3 median jump fix, XYZ from the per-pixel
triangulation coefficients, grey texture. Prints {"ms_per_frame": …} (median of repeats)."""
import json
import sys
import time

import numpy as np

d = sys.argv[1]
hi = np.load(f"{d}/high.npy")  # H×W×3 float32: the T1 images
lo = np.load(f"{d}/low.npy")   # H×W×3: the T2 images
aux = np.load(f"{d}/aux.npy")  # dx, dy, Φmin reference (T2)
co = np.load(f"{d}/coeff.npy")   # n0, n1, d0 (relative to c_ref)
co2 = np.load(f"{d}/coeff2.npy")  # d1, c_ref, 0
T1, T2 = 36.0, 380.0
TWO_PI = 2 * np.pi


def frame():
    i1, i2, i3 = hi[..., 0], hi[..., 1], hi[..., 2]
    j1, j2, j3 = lo[..., 0], lo[..., 1], lo[..., 2]
    nh, dh = np.sqrt(3) * (i1 - i3), 2 * i2 - i1 - i3
    nl, dl = np.sqrt(3) * (j1 - j3), 2 * j2 - j1 - j3
    ph, pl = np.arctan2(nh, dh), np.arctan2(nl, dl)
    bh, bl = np.sqrt(nh**2 + dh**2) / 3, np.sqrt(nl**2 + dl**2) / 3
    ah, al = (i1 + i2 + i3) / 3, (j1 + j2 + j3) / 3
    ok = (bh >= 15) & (bl >= 15) & (bh >= 0.15 * ah) & (bl >= 0.15 * al)
    ok &= np.maximum.reduce([i1, i2, i3, j1, j2, j3]) < 255
    ref = aux[..., 2]
    absl = pl + TWO_PI * np.ceil((ref - pl) / TWO_PI)
    k = np.round((absl * (T2 / T1) - ph) / TWO_PI)
    absh = np.where(ok, ph + TWO_PI * k, np.nan)
    # 3×3 median jump fix (edge-padded)
    p = np.pad(absh, 1, mode="edge")
    h, w = absh.shape
    stack = np.stack([p[y:y + h, x:x + w] for y in range(3) for x in range(3)])
    med = np.nanmedian(stack, axis=0)
    fixed = absh - TWO_PI * np.round((absh - med) / TWO_PI)
    c = fixed * (T1 / TWO_PI) - co2[..., 1]
    z = (co[..., 0] + co[..., 1] * c) / (co[..., 2] + co2[..., 0] * c)
    xyz = np.stack([z * aux[..., 0], z * aux[..., 1], z], axis=-1)
    tex = np.clip(np.round((ah + al) / 2), 0, 255).astype(np.uint8)
    return xyz, tex


import warnings

warnings.simplefilter("ignore")
frame()
times = []
start = time.perf_counter()
while len(times) < 5 or (time.perf_counter() - start < 2.0 and len(times) < 50):
    t = time.perf_counter()
    frame()
    times.append(time.perf_counter() - t)
times.sort()
print(json.dumps({"ms_per_frame": 1e3 * times[len(times) // 2], "numpy": np.__version__}))
