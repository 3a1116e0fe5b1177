"""What aloam and floam share: the local feature map (`_FeatureMap`) and `_LoamBase`, which holds the
settings, the pose and velocity state, the constant-velocity prediction (weak-axis aware), feature
preparation, the first scan and the fallback for bad input.
"""

from __future__ import annotations

import inspect
from collections import deque

import numpy as np

from lcr_core import se3
from lcr_core.errors import ConfigError
from lcr_core.geometry.voxel import voxel_downsample
from lcr_core.types import OdometryResult, Scan
from plugins.odometry.degeneracy import Degeneracy, assess, information_matrix, keep_speed_along, weak_prior
from plugins.odometry.features import Features, extract_features
from plugins.odometry.loam_match import _Cloud, _Matcher, _Target


class _FeatureMap:
    """The last `frames` feature scans in the world frame, voxel-downsampled when rebuilt."""

    def __init__(self, frames: int, edge_voxel: float, plane_voxel: float, k: int) -> None:
        self.edges: deque[np.ndarray] = deque(maxlen=frames)
        self.planes: deque[np.ndarray] = deque(maxlen=frames)
        self.edge_voxel, self.plane_voxel, self.k = edge_voxel, plane_voxel, k
        self.target: _Target | None = None

    def add(self, edges_world: np.ndarray, planes_world: np.ndarray) -> None:
        self.edges.append(edges_world)
        self.planes.append(planes_world)
        e, _ = voxel_downsample(np.vstack(list(self.edges)), self.edge_voxel)
        p, _ = voxel_downsample(np.vstack(list(self.planes)), self.plane_voxel)
        self.target = _Target(_Cloud(e, self.k), _Cloud(p, self.k))


class _LoamBase:
    """State and plumbing shared by aloam and floam."""

    def __init__(
        self,
        beams: int = 0,
        fov_up_deg: float = 2.0,
        fov_down_deg: float = -24.8,
        min_range: float = 1.0,
        max_range: float = 100.0,
        range_noise: float = 0.02,
        edge_threshold: float = 0.3,
        plane_threshold: float = 0.05,
        scan_plane_voxel: float = 0.6,
        max_edges: int = 1500,
        max_planes: int = 3000,
        map_frames: int = 20,
        map_edge_voxel: float = 0.4,
        map_plane_voxel: float = 0.8,
        neighbours: int = 5,
        max_match_distance: float = 1.5,
        plane_tolerance: float = 0.2,
        max_iterations: int = 12,
        kernel: float = 0.2,
        degeneracy_threshold: float = 0.05,
        constrain_weak_axis: bool = True,
        odometry_sigma: float = 0.05,
        weak_axis_sigma: float = 1.0,
        min_points: int = 50,
        min_matches: int = 30,
    ) -> None:
        if min_points < 1 or neighbours < 3 or map_frames < 1:
            raise ConfigError(f"odometry: min_points ({min_points}) and map_frames ({map_frames}) must be >= 1, "
                              f"neighbours ({neighbours}) >= 3")
        self.feature_args = dict(beams=beams, fov_up_deg=fov_up_deg, fov_down_deg=fov_down_deg,
                                 min_range=min_range, max_range=max_range, range_noise=range_noise,
                                 edge_threshold=edge_threshold,
                                 plane_threshold=plane_threshold, plane_voxel=scan_plane_voxel,
                                 max_edges=max_edges, max_planes=max_planes)
        self.matcher = _Matcher(neighbours, max_match_distance, plane_tolerance)
        self.map = _FeatureMap(map_frames, map_edge_voxel, map_plane_voxel, neighbours)
        self.solve_args = dict(matcher=self.matcher, threshold=degeneracy_threshold,
                               max_iterations=max_iterations, kernel=kernel, min_rows=min_matches,
                               constrain_weak_axis=constrain_weak_axis)
        self.threshold = degeneracy_threshold
        self.constrain = constrain_weak_axis
        self.sigma, self.weak_sigma = odometry_sigma, weak_axis_sigma
        self.min_points = min_points
        self.neighbours = neighbours
        self.pose: np.ndarray | None = None  # pose of the last scan
        self.velocity = np.eye(4)  # relative motion of the last scan, T_prev^-1 T_last
        # The relative motion of the last clearly well-constrained scan (eigenvalue at least twice
        # the threshold): near a tunnel portal the measure sinks gradually and the solve already
        # slips before it is flagged (measured: 6 % too fast for 200 m of tunnel otherwise).
        self.good_velocity: np.ndarray | None = None
        self.weak_axis_body: np.ndarray | None = None  # of the last scan, when it was degenerate

    # -- helpers ----------------------------------------------------------------------------------
    def _finite_points(self, scan: Scan) -> np.ndarray | None:
        pts = np.asarray(scan.points)
        if not np.isfinite(pts).all():  # the whole-array test first: 20x cheaper than per row
            pts = pts[np.isfinite(pts).all(axis=1)]
        return pts if len(pts) >= self.min_points else None

    def _predicted(self) -> np.ndarray:
        """Constant velocity; inside a degenerate stretch, the speed along the weak axis is that of
        the last well-constrained scan."""
        if self.pose is None:
            return np.eye(4)
        V = self.velocity.copy()
        if self.constrain and self.weak_axis_body is not None and self.good_velocity is not None:
            keep_speed_along(V, self.weak_axis_body, self.good_velocity)
        return self.pose @ V

    def _fallback(self) -> OdometryResult:
        """Nothing to register: coast on the constant-velocity prediction."""
        pose = self._predicted()
        pose[:3, :3] = se3.orthonormalize(pose[:3, :3])
        self.pose = pose
        return OdometryResult(pose=pose.copy(), degenerate=True, min_eigenvalue=0.0,
                              information=weak_prior(self.weak_sigma),
                              weak_axis=pose[:3, :3] @ np.array([1.0, 0.0, 0.0]))

    def _result(self, pose: np.ndarray, deg: Degeneracy) -> OdometryResult:
        # Re-orthonormalise: pose @ (prev^-1 @ pose) roughly doubles a rounding error every scan
        # (measured: a determinant of 0.90 after 40 scans without this).
        pose = pose.copy()
        pose[:3, :3] = se3.orthonormalize(pose[:3, :3])
        if self.pose is not None:
            self.velocity = se3.invert(self.pose) @ pose
            if deg.min_eigenvalue >= 2.0 * self.threshold:
                self.good_velocity = self.velocity
        self.weak_axis_body = deg.weak_axis_body if deg.degenerate else None
        self.pose = pose
        return OdometryResult(
            pose=pose.copy(),
            degenerate=deg.degenerate,
            min_eigenvalue=deg.min_eigenvalue,
            information=information_matrix(deg, self.sigma, self.weak_sigma),
            weak_axis=pose[:3, :3] @ deg.weak_axis_body,
        )

    def _first(self, feats: Features) -> OdometryResult:
        pose = np.eye(4)
        self.map.add(feats.edges, feats.planes)
        # The first scan against the map it just made: its own surfaces tell its degeneracy.
        rows = self.matcher.rows(pose, feats.edges, feats.planes, self.map.target)
        return self._result(pose, assess(rows.points, rows.normals, self.threshold))

    def _features(self, pts: np.ndarray, with_times: bool = False, scan_to_scan: bool = False) -> Features:
        return extract_features(pts, with_times=with_times, with_scan_to_scan=scan_to_scan, **self.feature_args)

    def prepare(self, scan: Scan) -> Features | None:
        """The scan's features (None: too few finite points). Pure and thread-safe: the tracking loop
        extracts the next scan's features while this one is registered (A-LOAM's scanRegistration
        node). register_frame(scan, prepared=...) takes the result."""
        pts = self._finite_points(scan)
        return None if pts is None else self._scan_features(pts)

    def _scan_features(self, pts: np.ndarray) -> Features:
        raise NotImplementedError

    # -- checkpoints (resume=true) ------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The motion state and the local map's feature scans (the map's search structure is rebuilt
        from them, as it is after every scan)."""
        def optional(value):
            return None if value is None else np.array(value, np.float64)

        return {"pose": optional(self.pose), "velocity": np.array(self.velocity, np.float64),
                "good_velocity": optional(self.good_velocity), "weak_axis_body": optional(self.weak_axis_body),
                "map": {"edges": _ragged(self.map.edges), "planes": _ragged(self.map.planes)}}

    def load_state_dict(self, state: dict) -> None:
        def optional(value, shape):
            return None if value is None else np.array(value, np.float64).reshape(shape)

        self.pose = optional(state["pose"], (4, 4))
        self.velocity = np.array(state["velocity"], np.float64).reshape(4, 4)
        self.good_velocity = optional(state["good_velocity"], (4, 4))
        self.weak_axis_body = optional(state["weak_axis_body"], (3,))
        edges, planes = _unragged(state["map"]["edges"]), _unragged(state["map"]["planes"])
        if len(edges) != len(planes):
            raise ValueError(f"odometry map: {len(edges)} edge scans for {len(planes)} planar ones")
        self.map = _FeatureMap(self.map.edges.maxlen, self.map.edge_voxel, self.map.plane_voxel, self.map.k)
        for e, p in zip(edges, planes, strict=True):
            self.map.add(e, p)


def _ragged(clouds) -> dict:
    """(N_i, 3) clouds as one array and their sizes (one checkpoint member, not one per scan)."""
    clouds = list(clouds)
    points = np.concatenate(clouds) if clouds else np.zeros((0, 3))
    return {"points": points, "sizes": np.array([len(c) for c in clouds], np.int64)}


def _unragged(part: dict) -> list[np.ndarray]:
    sizes = np.asarray(part["sizes"], np.int64)
    points = np.asarray(part["points"]).reshape(-1, 3)
    if sizes.sum() != len(points) or (sizes < 0).any():
        raise ValueError(f"odometry map: sizes add up to {sizes.sum()}, not to its {len(points)} points")
    return np.split(points, np.cumsum(sizes)[:-1]) if len(sizes) else []


def _base_kwargs(arguments: dict) -> dict:
    # The subclasses repeat the base signature so the config schema (derived from the constructor)
    # lists every setting; this forwards the shared ones.
    names = inspect.signature(_LoamBase.__init__).parameters
    return {k: v for k, v in arguments.items() if k in names and k != "self"}
