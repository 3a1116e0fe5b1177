"""LOAM-style front-ends: `aloam` (scan-to-scan, then scan-to-map) and `floam` (scan-to-map with a
two-stage distortion correction), written with numpy; the matcher's neighbour search and line /
plane fits run compiled (lcr_core/nn/grid_knn.py, loam_kernels.py) when Numba is there, else with
scipy's cKDTree and numpy (`COMPILED`).

Both minimise point-to-line (edge) and point-to-plane (planar) distances by Gauss-Newton with a
Cauchy-like weight (two steps per association, coarse-to-fine matching radius). An edge match
contributes two point-to-plane rows (the two directions perpendicular to its line), so one solver
serves both residual kinds, and the degeneracy measure (the smallest eigenvalue of sum(n n^T)/N,
degeneracy.py) is taken over all rows of the final solve. When it falls below the threshold (Zhang
et al., ICRA 2016), the update is restricted to the other directions, so the pose keeps the
constant-velocity prediction along the weak axis, i.e. the last well-constrained velocity.

Bad input (no points, fewer than `min_points` finite ones, too few matches, a failed solve): no
exception; the result is the constant-velocity prediction, flagged degenerate, `min_eigenvalue` 0,
a weak isotropic information and the scan's x axis as weak axis.
"""

from __future__ import annotations

import inspect
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from lcr_core import se3
from lcr_core.errors import ConfigError
from lcr_core.geometry.voxel import voxel_downsample
from lcr_core.nn.grid_knn import knn_within, radius_knn
from lcr_core.types import OdometryResult, Scan
from plugins.odometry import loam_kernels
from plugins.odometry.degeneracy import (
    Degeneracy,
    assess,
    information_matrix,
    translational_eigen,
    weak_prior,
)
from plugins.odometry.features import Features, extract_features
from plugins.odometry.linalg3 import covariances, eigvalsh3, eigvec3

# The compiled neighbour search and fits (Numba): the same neighbours as the KD-tree and the same
# fits as the numpy path to ~1e-7 (tests compare both); False runs the numpy path.
COMPILED = radius_knn is not None and loam_kernels.fit_planes is not None


def _exp(delta: np.ndarray) -> np.ndarray:
    """4x4 of a GTSAM-ordered twist [rotation, translation] (se3.exp takes translation first)."""
    return se3.exp(np.concatenate([delta[3:], delta[:3]]))


def _transform(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:3, :3].T + T[:3, 3]


class _Cloud:
    """Points to match against (`usable`: at least k of them), with a KD-tree for the numpy path."""

    def __init__(self, points: np.ndarray, k: int) -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.usable = len(points) >= k
        self._tree: cKDTree | None = None

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            # Unbalanced trees build twice as fast, and each map tree lives for one scan only.
            self._tree = cKDTree(self.points, balanced_tree=False, compact_nodes=False)
        return self._tree


@dataclass
class _Target:
    edges: _Cloud
    planes: _Cloud


@dataclass
class _Rows:
    points: np.ndarray  # (M, 3) scan frame
    normals: np.ndarray  # (M, 3) world (target) frame
    anchors: np.ndarray  # (M, 3) a point of each line / plane, target frame
    plane: np.ndarray  # (M,) bool: row comes from a planar match


def _neighbourhoods(cloud: _Cloud, queries: np.ndarray, k: int, max_dist: float):
    """The queries with k neighbours within max_dist, and those neighbours (nearest first)."""
    if not cloud.usable or len(queries) == 0:
        return np.zeros(0, np.int64), np.zeros((0, k, 3))
    if COMPILED:
        idx, found = knn_within(cloud.points, queries, k, max_dist)
        ok = np.flatnonzero(found)
    else:
        dist, idx = cloud.tree.query(queries, k=k, distance_upper_bound=max_dist)
        ok = np.flatnonzero(np.isfinite(dist[:, -1]))
    return ok, cloud.points[idx[ok]]


def _plane_fits(nb: np.ndarray, plane_tolerance: float, planarity: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which (M, k, 3) neighbourhoods are planar, their normals and centroids."""
    if COMPILED:
        return loam_kernels.fit_planes(nb, plane_tolerance, planarity)
    c, centred, cov = covariances(nb)
    vals = eigvalsh3(cov)
    n = eigvec3(cov, vals[:, 0])
    thick = np.abs(np.einsum("mki,mi->mk", centred, n)).max(axis=1)
    return (thick < plane_tolerance) & (vals[:, 0] < planarity * vals[:, 1]), n, c


def _line_fits(nb: np.ndarray, line_ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Which (M, k, 3) neighbourhoods are linear, two unit directions perpendicular to each line
    (rows of the linear ones only) and the centroids."""
    if COMPILED:
        good, e1, e2, c = loam_kernels.fit_lines(nb, line_ratio)
        return good, e1[good], e2[good], c
    c, _, cov = covariances(nb)
    vals = eigvalsh3(cov)
    good = vals[:, 2] > line_ratio * np.maximum(vals[:, 1], 1e-12)
    e1, e2 = _perpendiculars(eigvec3(cov[good], vals[good, 2]))
    return good, e1, e2, c


def _perpendiculars(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each unit direction in d and to each other."""
    helper = np.zeros_like(d)
    helper[np.arange(len(d)), np.argmin(np.abs(d), axis=1)] = 1.0
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(d, e1)


class _Matcher:
    def __init__(self, k: int = 5, max_dist: float = 1.5, plane_tolerance: float = 0.2,
                 line_ratio: float = 10.0, planarity: float = 0.05) -> None:
        # Strict shape tests: in a tunnel, blobs taken for lines or planes give rows along the
        # tunnel that lock the scan onto its own ring pattern (measured: 9 m of slip in 25 m).
        self.planarity = planarity
        self.k, self.max_dist, self.plane_tolerance, self.line_ratio = k, max_dist, plane_tolerance, line_ratio

    def rows(self, T: np.ndarray, edges: np.ndarray, planes: np.ndarray, target: _Target,
             max_dist: float | None = None) -> _Rows:
        max_dist = self.max_dist if max_dist is None else max_dist
        parts = []
        ok, nb = _neighbourhoods(target.planes, _transform(T, planes), self.k, max_dist)
        if len(ok):
            good, n, c = _plane_fits(nb, self.plane_tolerance, self.planarity)
            parts.append((planes[ok[good]], n[good], c[good], True))
        ok, nb = _neighbourhoods(target.edges, _transform(T, edges), self.k, max_dist)
        if len(ok):
            good, e1, e2, c = _line_fits(nb, self.line_ratio)
            p = edges[ok[good]]
            parts.append((np.vstack([p, p]), np.vstack([e1, e2]), np.vstack([c[good], c[good]]), False))
        if not parts:
            z = np.zeros((0, 3))
            return _Rows(z, z, z, np.zeros(0, bool))
        return _Rows(
            np.vstack([p[0] for p in parts]),
            np.vstack([p[1] for p in parts]),
            np.vstack([p[2] for p in parts]),
            np.concatenate([np.full(len(p[0]), p[3]) for p in parts]),
        )


@dataclass
class _Solution:
    pose: np.ndarray
    degeneracy: Degeneracy
    ok: bool


def _gauss_newton_step(T: np.ndarray, rows: _Rows, kernel: float, threshold: float,
                       constrain_weak_axis: bool) -> np.ndarray:
    """One weighted Gauss-Newton step [rotation, translation] (right perturbation of T)."""
    n_body = rows.normals @ T[:3, :3]
    r = np.einsum("mi,mi->m", _transform(T, rows.points) - rows.anchors, rows.normals)
    J = np.hstack([np.cross(rows.points, n_body), n_body])
    Jw = J * (1.0 / (1.0 + (r / kernel) ** 2))[:, None]
    H = Jw.T @ J
    g = Jw.T @ r
    H += 1e-6 * np.trace(H) / 6.0 * np.eye(6)
    lam, axis = translational_eigen(n_body)
    if constrain_weak_axis and lam < threshold:
        # Solution remapping (Zhang et al. 2016): no step along the unobserved translation.
        a = np.concatenate([np.zeros(3), axis])
        B = np.linalg.svd(np.eye(6) - np.outer(a, a))[0][:, :5]
        delta = -B @ np.linalg.solve(B.T @ H @ B, B.T @ g)
    else:
        delta = -np.linalg.solve(H, g)
    # A trust region: no single step moves more than 1 m or turns more than 0.2 rad.
    return delta * min(1.0, 1.0 / max(np.linalg.norm(delta[3:]), 1e-12), 0.2 / max(np.linalg.norm(delta[:3]), 1e-12))


def _solve(
    T0: np.ndarray,
    edges: np.ndarray,
    planes: np.ndarray,
    target: _Target,
    matcher: _Matcher,
    threshold: float,
    max_iterations: int,
    kernel: float,
    min_rows: int,
    constrain_weak_axis: bool,
) -> _Solution:
    T = T0.copy()
    rows = None
    # Coarse to fine: wide matching first, so a poor prediction (the first motion after a
    # standstill, a sudden brake) still finds its surfaces, until steps are below 5 cm; then the
    # usual radius to convergence (2 mm, 0.01 degree).
    for max_dist, iterations, tol in ((2.0 * matcher.max_dist, 3, 0.05), (matcher.max_dist, max_iterations, 2e-3)):
        for _ in range(iterations):
            rows = matcher.rows(T, edges, planes, target, max_dist)
            if len(rows.points) < min_rows:
                break
            # Two Gauss-Newton steps per association: matching (the KD-tree) is the dear part.
            for _ in range(2):
                try:
                    delta = _gauss_newton_step(T, rows, kernel, threshold, constrain_weak_axis)
                except np.linalg.LinAlgError:
                    delta = np.full(6, np.nan)
                if not np.isfinite(delta).all():
                    return _Solution(T0, assess(np.zeros((0, 3)), np.zeros((0, 3)), threshold), False)
                T = T @ _exp(delta)
            if np.linalg.norm(delta[3:]) < tol and np.linalg.norm(delta[:3]) < 0.1 * tol:
                break
    if rows is None or len(rows.points) < min_rows:
        return _Solution(T0, assess(np.zeros((0, 3)), np.zeros((0, 3)), threshold), False)
    n_body = rows.normals @ T[:3, :3]
    return _Solution(T, assess(rows.points, n_body, threshold), True)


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
            a = self.weak_axis_body
            V[:3, 3] += a * (a @ self.good_velocity[:3, 3] - a @ V[:3, 3])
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


def _base_kwargs(arguments: dict) -> dict:
    # The subclasses repeat the base signature so the config schema (derived from the constructor)
    # lists every setting; this forwards the shared ones.
    names = inspect.signature(_LoamBase.__init__).parameters
    return {k: v for k, v in arguments.items() if k in names and k != "self"}


class ALoamOdometry(_LoamBase):
    """A-LOAM-like: scan-to-scan odometry (sharp/flat points against the previous scan's features),
    then scan-to-map refinement against a local map of recent feature scans."""

    def __init__(
        self,
        *,
        scan_to_scan_iterations: int = 6,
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
        super().__init__(**_base_kwargs(locals()))
        self.scan_iterations = scan_to_scan_iterations
        self.previous: _Target | None = None

    def _scan_features(self, pts: np.ndarray) -> Features:
        return self._features(pts, scan_to_scan=True)

    def register_frame(self, scan: Scan, prepared: Features | None = None) -> OdometryResult:
        feats = prepared if prepared is not None else self.prepare(scan)
        if feats is None:
            return self._fallback()
        if self.pose is None:
            result = self._first(feats)
        else:
            relative = se3.invert(self.pose) @ self._predicted()  # the (weak-axis aware) prediction
            if self.previous is not None:
                args = dict(self.solve_args, max_iterations=self.scan_iterations)
                s2s = _solve(relative, feats.sharp, feats.flat, self.previous, **args)
                if s2s.ok:
                    relative = s2s.pose
            s2m = _solve(self.pose @ relative, feats.edges, feats.planes, self.map.target, **self.solve_args)
            if not s2m.ok:
                return self._fallback()
            result = self._result(s2m.pose, s2m.degeneracy)
            self.map.add(_transform(s2m.pose, feats.edges), _transform(s2m.pose, feats.planes))
        self.previous = _Target(_Cloud(feats.edges, self.neighbours), _Cloud(feats.planes, self.neighbours))
        return result


class FLoamOdometry(_LoamBase):
    """F-LOAM-like: scan-to-map only. Stage one undistorts the features with the constant-velocity
    prediction and solves; stage two undistorts them again with the solved motion before they enter
    the map. `deskew=False` (the default) is for scans that are already motion-compensated or
    instantaneous (simulated ones): deskewing those would add the distortion it means to remove."""

    def __init__(
        self,
        *,
        deskew: bool = False,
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
        super().__init__(**_base_kwargs(locals()))
        self.deskew = deskew

    @staticmethod
    def _undistort(points: np.ndarray, times: np.ndarray | None, motion: np.ndarray) -> np.ndarray:
        """Points measured at sweep fraction t, moved into the sensor frame of the sweep's start (the
        scan's pose, as in lcr_core.data.sim), with `motion` the sensor's motion over one sweep.
        First order in the twist: a sweep turns a few degrees at most."""
        if times is None or len(points) == 0:
            return points
        xi = se3.log(motion)  # (translation, rotation)
        s = times[:, None]
        return points + s * (np.cross(xi[3:], points) + xi[:3])

    def _scan_features(self, pts: np.ndarray) -> Features:
        return self._features(pts, with_times=self.deskew)

    def register_frame(self, scan: Scan, prepared: Features | None = None) -> OdometryResult:
        feats = prepared if prepared is not None else self.prepare(scan)
        if feats is None:
            return self._fallback()
        if self.pose is None:
            return self._first(feats)
        edges = self._undistort(feats.edges, feats.edge_times, self.velocity)
        planes = self._undistort(feats.planes, feats.plane_times, self.velocity)
        sol = _solve(self._predicted(), edges, planes, self.map.target, **self.solve_args)
        if not sol.ok:
            return self._fallback()
        motion = se3.invert(self.pose) @ sol.pose
        edges = self._undistort(feats.edges, feats.edge_times, motion)
        planes = self._undistort(feats.planes, feats.plane_times, motion)
        result = self._result(sol.pose, sol.degeneracy)
        self.map.add(_transform(sol.pose, edges), _transform(sol.pose, planes))
        return result
