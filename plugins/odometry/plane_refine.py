"""Point-to-plane refinement of a pose against a map of points (kiss_icp's `plane_refine`).

kiss-icp aligns points to points. A spinning LiDAR samples the ground in rings that move with the
car, and a point-to-point residual between rings has a part along the ground, which a small tilt of
the scan can reduce as well as a translation can: the estimate pitches a little at every scan and the
trajectory climbs or sinks (kiss-icp on sim-town-00 rendered with 16 beams: -0.058 degrees of pitch a
scan, 51 m of height after one 1.7 km drive; A-LOAM, whose plane rows measure only the distance
across a surface, -0.0004 degrees). A point-to-plane residual ignores where on the surface a point
lands, so the rings' spacing cannot bias it.

The planes are fitted once per scan, to the map's neighbours of the scan's points placed by the pose
being refined; a few robust Gauss-Newton steps then solve for a small correction over the chosen axes, in the
world frame, about the sensor's position (`rpz`: roll, pitch and height, which the ground observes;
`full`: all six).
"""

from __future__ import annotations

import numpy as np

from lcr_core import se3
from lcr_core.nn.grid_knn import knn_within
from plugins.odometry.pca_kernel import pca_normals_at

AXES = {"rpz": (0, 1, 5), "full": (0, 1, 2, 3, 4, 5)}


def map_planes(map_points: np.ndarray, queries: np.ndarray, k: int, radius: float, planarity: float,
               min_spread: float = 0.3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each query (world frame) with k map neighbours within `radius` that form a plane: the
    neighbours' centroid and the plane's unit normal; and which queries those are. A plane's second
    spread must be at least `min_spread` of its first (standard deviations): see refine_to_map."""
    idx, close = knn_within(map_points, queries, k, radius)
    keep = np.flatnonzero(close)
    if len(keep) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), keep
    normals, ok = pca_normals_at(map_points, idx[keep], planarity, min_spread)
    keep, normals = keep[ok], normals[ok]
    centroids = map_points[idx[keep]].mean(axis=1)
    return centroids, normals, keep


def _observed_step(J: np.ndarray, w: np.ndarray, r: np.ndarray, lever: float, rotations: int,
                   min_eigenvalue: float) -> np.ndarray:
    """The Gauss-Newton step restricted to well-observed directions (solution remapping, Zhang,
    Kaess & Singh 2016): rotations are scaled by the points' mean lever arm so both kinds of axis
    are in metres, and eigen-directions of the weighted J^T J whose eigenvalue is below
    `min_eigenvalue` of the total weight get no step, so noise cannot push the pose along them."""
    scale = np.r_[np.full(rotations, max(lever, 1e-6)), np.ones(J.shape[1] - rotations)]
    Js = J / scale
    H = Js.T @ (Js * w[:, None])
    vals, vecs = np.linalg.eigh(H)
    keep = vals > min_eigenvalue * w.sum()
    g = vecs.T @ (Js.T @ (w * r))
    step = -(vecs[:, keep] @ (g[keep] / vals[keep]))
    return step / scale


def refine_to_map(pose: np.ndarray, points: np.ndarray, map_points: np.ndarray, axes: str = "rpz",
                  k: int = 7, radius: float = 2.0, planarity: float = 0.2,
                  kernel: float | tuple[float, ...] = (0.5, 0.25, 0.1),
                  max_residual: float = 0.5, iterations: int = 5, min_rows: int = 30,
                  min_eigenvalue: float = 0.01, min_spread: float = 0.3) -> np.ndarray:
    """`pose` (scan to world, 4x4) corrected so that `points` (scan frame) lie on the map's planes,
    over `axes` only (AXES). A Geman-McClure weight and a cut at `max_residual` keep points on new
    surfaces or moving objects from pulling; its scale (metres) narrows over the iterations
    (`kernel`: one per iteration, the last repeated). A narrow kernel from the start anchors the
    solution to the estimate it refines: the points that see kiss-icp's error best are those it
    misplaces most, and a 0.1 m kernel discounts them (sim-town-00 with 64 beams, 200 scans: the
    steps stay 3.4 % short and the yaw drifts 0.019 degrees a scan, a 11 m end error; with 0.5,
    0.25 then 0.1 m, 0.03 % and 0.09 m). With fewer than
    `min_rows` planes the pose is returned as it is. Directions the planes hardly observe (a
    tunnel's axis) are not moved: see _observed_step. Neighbourhoods that are nearly a line are
    no plane (`min_spread`): 7 neighbours on one ground ring are an arc whose fitted "normal" is
    perpendicular to the beams, tilted toward the sensor, so a residual along it pulls the scan
    toward zero motion as the rings move with the car."""
    dofs = list(AXES[axes])
    pose = np.array(pose, dtype=np.float64)
    if len(points) == 0 or len(map_points) < k:
        return pose
    world = points @ pose[:3, :3].T + pose[:3, 3]
    centroids, normals, keep = map_planes(map_points, world, k, radius, planarity, min_spread)
    if len(keep) < min_rows:
        return pose
    p = world[keep]
    centre = pose[:3, 3].copy()
    correction = np.eye(4)
    kernels = tuple(np.atleast_1d(np.asarray(kernel, dtype=np.float64)))
    for it in range(iterations):
        q = p @ correction[:3, :3].T + correction[:3, 3]
        r = np.einsum("ij,ij->i", q - centroids, normals)
        use = np.abs(r) < max_residual
        if use.sum() < min_rows:
            break
        J = np.hstack([np.cross(q[use] - centre, normals[use]), normals[use]])[:, dofs]
        width = kernels[min(it, len(kernels) - 1)]
        w = 1.0 / (1.0 + (r[use] / width) ** 2) ** 2
        step = _observed_step(J, w, r[use], lever=np.sqrt(np.mean(np.sum((q[use] - centre) ** 2, 1))),
                              rotations=sum(d < 3 for d in dofs), min_eigenvalue=min_eigenvalue)
        delta = np.zeros(6)
        delta[dofs] = step
        # a rotation about the sensor's position, then a translation
        T = np.eye(4)
        T[:3, :3] = se3.so3_exp(delta[:3])
        T[:3, 3] = centre + delta[3:] - T[:3, :3] @ centre
        correction = T @ correction
        centre = T[:3, :3] @ centre + T[:3, 3]
        if np.linalg.norm(step) < 1e-7:
            break
    return correction @ pose
