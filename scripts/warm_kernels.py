"""Compile the Numba kernels once at setup (they are cached in __pycache__), so the first `lcr`
run of a fresh clone does not spend ~10 s compiling them in the middle of its SLAM loop."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    start = time.perf_counter()
    from plugins.odometry.degeneracy import assess, normals_from_cloud, plane_degeneracy
    from tests.synthetic import pose_xy_yaw, scan_at, street_scene

    scene = street_scene(seed=0)
    a = scan_at(scene, pose_xy_yaw(10.0, 0.0), beams=32, azimuths=720, index=0)
    b = scan_at(scene, pose_xy_yaw(12.0, 0.3, 0.05), beams=32, azimuths=720, index=1)
    queries = a.points[::50].astype(np.float64)
    normals, ok = normals_from_cloud(a.points.astype(np.float64), queries, k=7, radius=3.0)
    assess(queries[ok], normals[ok], 0.05)
    plane_degeneracy(a.points.astype(np.float64), queries, 0.05, k=7, radius=3.0)  # kiss_icp's measure
    from plugins.odometry.loam import ALoamOdometry  # its matcher, curvature and voxel kernels

    loam = ALoamOdometry()
    for scan in (a, b):
        loam.register_frame(scan)
    weights = ROOT / "weights" / "lcrnet_sim.pt"
    if weights.is_file():
        from plugins.registration.lcrnet import LCRNetLGR
        from plugins.retrieval.lcrnet import LCRNetRetrieval

        LCRNetRetrieval(checkpoint=str(weights)).describe(a)
        LCRNetLGR(checkpoint=str(weights)).register(b, a)
    print(f"setup: compiled the Numba kernels in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
