"""Shared pieces of the classical registration plugins: cloud preparation and the reliability of an
aligned pair (fitness-based score and the degeneracy of the matched geometry)."""

from __future__ import annotations

import weakref
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d

from lcr_core.errors import DataError
from lcr_core.types import Scan


def prepare(scan: Scan, voxel_size: float, normal_radius: float, normal_max_nn: int = 30) -> o3d.geometry.PointCloud:
    """Voxel-downsampled cloud with normals oriented towards the sensor (FPFH needs a consistent side)."""
    pts = np.asarray(scan.points, dtype=np.float64)
    if len(pts) == 0:
        raise DataError(f"registration: scan {scan.index} has no points")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if voxel_size > 0:
        pcd = pcd.voxel_down_sample(voxel_size)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius, max_nn=normal_max_nn))
    pcd.orient_normals_towards_camera_location(np.zeros(3))
    return pcd


class ScanCache:
    """Per-scan results (prepared clouds, features) for the last few scans seen.

    Loop closing registers one query against several candidates and relocalization re-uses its
    reference keyframe, so the same Scan objects come back; entries are keyed by object identity
    and checked with a weak reference, so a recycled id never returns another scan's cloud.
    """

    def __init__(self, size: int = 16) -> None:
        self.size = size
        self._items: OrderedDict[int, tuple[weakref.ref, Any]] = OrderedDict()

    def __getstate__(self) -> dict:
        return {"size": self.size}  # a cache: checkpoints (resume=true) start it empty

    def __setstate__(self, state: dict) -> None:
        self.size = state["size"]
        self._items = OrderedDict()

    def get(self, scan: Scan, build: Callable[[Scan], Any]) -> Any:
        key = id(scan)
        item = self._items.get(key)
        if item is not None and item[0]() is scan:
            self._items.move_to_end(key)
            return item[1]
        value = build(scan)
        if self.size > 0:
            self._items[key] = (weakref.ref(scan), value)
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return value


def degeneracy(normals: np.ndarray) -> tuple[float, np.ndarray]:
    """Smallest eigenvalue of sum(n n^T) / N over unit normals (0: a direction is unconstrained,
    1/3: isotropic) and its eigenvector, the least constrained translation direction."""
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if len(n) == 0:
        return 0.0, np.array([1.0, 0.0, 0.0])
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    values, vectors = np.linalg.eigh(n.T @ n / len(n))
    return float(max(values[0], 0.0)), vectors[:, 0]


def point_to_point_information(target_points: np.ndarray) -> np.ndarray:
    """6x6 J^T J of point-to-point residuals at the matched target points, rotation first (GTSAM order)."""
    p = np.asarray(target_points, dtype=np.float64).reshape(-1, 3)
    info = np.zeros((6, 6))
    if len(p) == 0:
        return info
    # Residual Jacobian of a small motion (w, t) at point p: [-hat(p) | I].
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    skew = np.zeros((len(p), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -z, y, -x
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = z, -y, x
    J = np.concatenate([-skew, np.broadcast_to(np.eye(3), (len(p), 3, 3))], axis=2).reshape(-1, 6)
    return J.T @ J


@dataclass
class Assessment:
    """How well a transform aligns two prepared clouds."""

    fitness: float  # share of source points with a target point within the distance
    rmse: float  # RMS distance over those pairs
    pairs: int  # matched pairs within the distance
    inliers: int  # pairs within the tighter inlier distance
    score: float  # reliability in [0, 1]
    min_eigenvalue: float
    weak_axis: np.ndarray
    information: np.ndarray


def alignment_score(fitness: float, rmse: float, distance: float) -> float:
    """The reliability score of an alignment: the share of overlapping points, discounted by how far
    apart they still are (rmse over the pairs within `distance`)."""
    return float(np.clip(fitness * (1.0 - rmse / distance), 0.0, 1.0))


def assess(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, transform: np.ndarray,
           distance: float, inlier_distance: float,
           correspondences: np.ndarray | None = None) -> Assessment:
    """Score an alignment. `correspondences` (M, 2) source/target indices, when the caller already has
    them for `transform` at `distance` (ICP's last iteration), skip one nearest-neighbour search.

    score = fitness * (1 - rmse / distance): the share of overlapping points, discounted by how far
    apart they still are. min_eigenvalue: degeneracy of the matched target normals.
    """
    if correspondences is None:
        result = o3d.pipelines.registration.evaluate_registration(source, target, distance, transform)
        correspondences = np.asarray(result.correspondence_set)
    corr = np.asarray(correspondences, dtype=np.int64).reshape(-1, 2)
    n_source = max(len(source.points), 1)
    if len(corr) == 0:
        return Assessment(0.0, float("inf"), 0, 0, 0.0, 0.0, np.array([1.0, 0.0, 0.0]), np.zeros((6, 6)))
    src = np.asarray(source.points)[corr[:, 0]] @ transform[:3, :3].T + transform[:3, 3]
    tgt = np.asarray(target.points)[corr[:, 1]]
    residual = np.linalg.norm(src - tgt, axis=1)
    fitness = len(corr) / n_source
    rmse = float(np.sqrt(np.mean(residual**2)))
    score = alignment_score(fitness, rmse, distance)
    inlier = residual < inlier_distance
    min_eig, weak = degeneracy(np.asarray(target.normals)[corr[inlier, 1]])
    return Assessment(fitness, rmse, len(corr), int(inlier.sum()), score, min_eig, weak,
                      point_to_point_information(tgt[inlier]))
