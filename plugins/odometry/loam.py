"""LOAM-style front-ends: `aloam` (scan-to-scan, then scan-to-map) and `floam` (scan-to-map with a
two-stage distortion correction), written with numpy; the matcher's neighbour search and line /
plane fits run compiled (lcr_core/nn/grid_knn.py, loam_kernels.py) when Numba is there, else with
scipy's cKDTree and numpy (`loam_match.COMPILED`).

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

This module holds the two odometry classes; the matching is in loam_match.py, the solve in
loam_solve.py, the state and settings they share in loam_base.py.
"""

from __future__ import annotations

import numpy as np

from lcr_core import se3
from lcr_core.types import OdometryResult, Scan
from plugins.odometry.features import Features
from plugins.odometry.loam_base import _base_kwargs, _LoamBase
from plugins.odometry.loam_match import _Cloud, _Target, _transform
from plugins.odometry.loam_solve import _solve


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

    def state_dict(self) -> dict:
        state = super().state_dict()
        prev = self.previous
        state["previous"] = None if prev is None else {"edges": prev.edges.points, "planes": prev.planes.points}
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        prev = state["previous"]
        self.previous = None if prev is None else _Target(
            _Cloud(np.asarray(prev["edges"]).reshape(-1, 3), self.neighbours),
            _Cloud(np.asarray(prev["planes"]).reshape(-1, 3), self.neighbours))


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
