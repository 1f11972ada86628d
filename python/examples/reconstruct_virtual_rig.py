"""Reconstruct a virtual-rig capture and show it: depth map and texture with matplotlib, and
the point cloud with Open3D when it is installed.

    python examples/reconstruct_virtual_rig.py [--scene sphere|steps|bust] [--save out.png]
"""

import argparse
from typing import Optional

import numpy as np
import numpy.typing as npt

import fringecast as fc


def reconstruct(scene: str) -> fc.Frame:
    """Render one frame of `scene` with the virtual rig and reconstruct it."""
    sim = fc.simulate(scene, noise=1.0)[0]
    sensor = fc.Sensor(fc.Calibration.virtual_rig(), fc.PatternSet.two_frequency())
    frame = sensor.process(sim.images)
    z = frame.xyz[..., 2]
    truth = sim.truth_xyz[..., 2]
    both = frame.mask & np.isfinite(truth)
    err = np.abs(z[both] - truth[both])
    print(f"{frame.valid} valid pixels, median |z error| {np.median(err):.3f} mm")
    return frame


def show(frame: fc.Frame, save: Optional[str]) -> None:
    """Depth map and texture side by side (matplotlib), then the cloud (Open3D, optional)."""
    import matplotlib

    if save:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    depth: npt.NDArray[np.float32] = np.where(frame.mask, frame.xyz[..., 2], np.nan)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    im = a.imshow(depth, cmap="viridis")
    a.set_title("depth z (mm)")
    fig.colorbar(im, ax=a)
    b.imshow(frame.texture)
    b.set_title("texture")
    if save:
        fig.savefig(save, dpi=100)
    else:
        plt.show()
    try:
        import open3d as o3d
    except ImportError:
        return
    pts = frame.xyz[frame.mask].astype(np.float64)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    cloud.colors = o3d.utility.Vector3dVector(frame.texture[frame.mask] / 255.0)
    if not save:
        o3d.visualization.draw_geometries([cloud])


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--scene", default="sphere")
    p.add_argument("--save", default=None, help="write the figure here instead of showing it")
    p.add_argument("--no-plot", action="store_true")
    a = p.parse_args()
    frame = reconstruct(a.scene)
    if not a.no_plot:
        show(frame, a.save)


if __name__ == "__main__":
    main()
