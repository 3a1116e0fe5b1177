"""Degeneracy of a point-to-plane solve (Zhang, Kaess & Singh, ICRA 2016) and the information it carries.

Every odometry here ends with point-to-plane rows: a point p in the scan (body) frame, a unit normal n
(also body frame) of the surface it was matched to. The Jacobian of one row with respect to a right
perturbation [w, v] of the pose (GTSAM's order: rotation, then translation) is [p x n, n]. The measure
is the smallest eigenvalue of the translational block of J^T J / N, i.e. of
sum(n n^T) / N: 1/3 when normals point every way, 0 when one direction is never observed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcr_core.nn.grid_knn import knn_within
from plugins.odometry.linalg3 import covariances, eigvalsh3, eigvec3
from plugins.odometry.pca_kernel import pca_normals_at, plane_row_moments, row_moments


@dataclass(frozen=True)
class Degeneracy:
    min_eigenvalue: float  # smallest eigenvalue of sum(n n^T)/N, in [0, 1/3]
    weak_axis_body: np.ndarray  # eigenvector of that eigenvalue, scan frame
    degenerate: bool
    jtj: np.ndarray  # 6x6 J^T J / N of every row given, [rotation, translation], scan frame
    count: int  # number of plane rows behind min_eigenvalue


def jacobian_rows(points_body: np.ndarray, normals_body: np.ndarray) -> np.ndarray:
    """(N, 6) Jacobians [p x n, n] of point-to-plane residuals under a right perturbation."""
    return np.hstack([np.cross(points_body, normals_body), normals_body])


def _smallest_eigen(M: np.ndarray) -> tuple[float, np.ndarray]:
    vals, vecs = np.linalg.eigh(M)
    axis = vecs[:, 0]
    # A sign convention keeps the reported axis stable from scan to scan.
    axis = axis if axis[np.argmax(np.abs(axis))] > 0 else -axis
    return float(max(vals[0], 0.0)), axis


def translational_eigen(normals: np.ndarray) -> tuple[float, np.ndarray]:
    """Smallest eigenvalue and its eigenvector of sum(n n^T)/N."""
    if len(normals) == 0:
        return 0.0, np.array([1.0, 0.0, 0.0])
    return _smallest_eigen(normals.T @ normals / len(normals))


def assess(
    points_body: np.ndarray,
    normals_body: np.ndarray,
    threshold: float,
    plane_rows: np.ndarray | None = None,
    min_rows: int = 30,
) -> Degeneracy:
    """Degeneracy of the rows of a final solve. `plane_rows` masks the rows that come from planes
    (edge rows also constrain the pose, but the measure and its threshold are defined on planes)."""
    mask = np.ones(len(normals_body), bool) if plane_rows is None else np.asarray(plane_rows, bool)
    count = int(mask.sum())
    if len(points_body) == 0:
        return _from_moments(None, None, 0, count, threshold, min_rows)
    jtj, nn = row_moments(np.ascontiguousarray(points_body, dtype=np.float64),
                          np.ascontiguousarray(normals_body, dtype=np.float64), mask)
    return _from_moments(jtj, nn, len(points_body), count, threshold, min_rows)


def _from_moments(jtj: np.ndarray | None, nn: np.ndarray | None, rows: int, count: int, threshold: float,
                  min_rows: int) -> Degeneracy:
    """The Degeneracy of `rows` rows from row_moments' sums (J^T J, and sum(n n^T) of `count` plane rows)."""
    if rows == 0:
        return Degeneracy(0.0, np.array([1.0, 0.0, 0.0]), bool(0.0 < threshold), np.zeros((6, 6)), count)
    lam, axis = _smallest_eigen(nn / count) if count else (0.0, np.array([1.0, 0.0, 0.0]))
    if count < min_rows:
        lam = 0.0
    return Degeneracy(lam, axis, bool(lam < threshold), jtj / rows, count)


def information_matrix(
    deg: Degeneracy,
    sigma: float,
    weak_axis_sigma: float,
    max_sigma: float = 100.0,
) -> np.ndarray:
    """6x6 information of the relative motion, GTSAM order [rotation, translation], scan frame.

    J^T J / N is scaled so that a translation fully constrained by normals (eigenvalue 1/3) has the
    standard deviation `sigma`: the N residuals of a scan are far from independent, so J^T J itself
    would claim millimetres. When degenerate, `weak_axis_sigma` is added to the standard deviation
    along the weak axis, so a pose graph lets loop closures move the slip. `max_sigma` bounds the
    covariance of directions no row observes (the matrix stays invertible).
    """
    info = deg.jtj * (3.0 / sigma**2) + np.eye(6) / max_sigma**2
    if deg.degenerate:
        cov = np.linalg.inv(info)
        a = np.concatenate([np.zeros(3), deg.weak_axis_body])
        cov = cov + weak_axis_sigma**2 * np.outer(a, a)
        info = np.linalg.inv(cov)
    return 0.5 * (info + info.T)


def keep_speed_along(step: np.ndarray, axis: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """`step` (a relative motion, 4x4) with its translation along the unit `axis` replaced by that of
    `reference`: a degenerated scan moves along its weak axis at the last well-constrained speed.
    Changes `step` in place and returns it."""
    step[:3, 3] += axis * (axis @ reference[:3, 3] - axis @ step[:3, 3])
    return step


def weak_prior(weak_sigma: float, rotation_sigma: float = 0.1) -> np.ndarray:
    """Information of a relative motion nothing measured (a skipped or failed scan)."""
    return np.diag([rotation_sigma**-2] * 3 + [weak_sigma**-2] * 3)


def pca_normals(
    neighbours: np.ndarray, planarity: float = 0.1, min_spread: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """Normals of (M, k, 3) neighbourhoods by PCA, and which of them are planar.

    Planar: the thickness (smallest eigenvalue) is below `planarity` times the middle one, and the
    neighbourhood is no line (middle eigenvalue above `min_spread`^2 times the largest): a lone LiDAR
    ring leaves the normal's direction arbitrary."""
    _, _, cov = covariances(neighbours)
    vals = eigvalsh3(cov)
    normals = eigvec3(cov, vals[:, 0])
    ok = (vals[:, 0] < planarity * vals[:, 1]) & (vals[:, 1] > min_spread**2 * vals[:, 2])
    return normals, ok


def normals_from_cloud(
    cloud: np.ndarray,
    queries: np.ndarray,
    k: int = 10,
    radius: float = 2.0,
    planarity: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Surface normals at `queries` from their k nearest neighbours in `cloud` (all within `radius`);
    returns (normals (M, 3), valid mask (M,)). Compiled: the neighbours of cKDTree.query(queries, k,
    distance_upper_bound=radius) and pca_normals' numbers, without their per-call overheads."""
    if len(cloud) < k or len(queries) == 0:
        return np.zeros((len(queries), 3)), np.zeros(len(queries), bool)
    cloud = np.ascontiguousarray(cloud, dtype=np.float64)
    idx, close = knn_within(cloud, queries, k, radius)
    normals = np.zeros((len(queries), 3))
    valid = np.zeros(len(queries), bool)
    if close.any():
        n, ok = pca_normals_at(cloud, idx[close], planarity, 0.05)
        normals[close] = n
        valid[close] = ok
    return normals, valid


def plane_degeneracy(
    cloud: np.ndarray,
    queries: np.ndarray,
    threshold: float,
    k: int = 10,
    radius: float = 2.0,
    planarity: float = 0.1,
    min_rows: int = 30,
) -> Degeneracy:
    """assess() of the rows at `queries` whose normals_from_cloud normal is valid, the same numbers,
    with the normals, the selection and the moments in one compiled pass (kiss_icp's measure, once a
    scan: 0.43 -> 0.33 ms on 524 queries, the largest part of what the plugin adds to kiss-icp)."""
    if len(cloud) < k or len(queries) == 0:
        return _from_moments(None, None, 0, 0, threshold, min_rows)
    cloud = np.ascontiguousarray(cloud, dtype=np.float64)
    queries = np.ascontiguousarray(queries, dtype=np.float64)
    idx, _ = knn_within(cloud, queries, k, radius)
    jtj, nn, count = plane_row_moments(cloud, queries, idx, planarity, 0.05)
    return _from_moments(jtj, nn, count, count, threshold, min_rows)  # every row kept is a plane row
