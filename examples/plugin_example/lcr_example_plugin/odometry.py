"""Scan-to-scan point-to-plane ICP (Open3D) with a constant-velocity initial guess."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from lcr_core.types import OdometryResult, Scan

reg = o3d.pipelines.registration


class PointToPlaneOdometry:
    """Registers each scan to the previous one. Scans with fewer than `min_points` points keep the
    constant-velocity prediction and are reported degenerate."""

    def __init__(self, voxel_size: float = 0.3, max_distance: float = 1.5, iterations: int = 30,
                 min_points: int = 50) -> None:
        self.voxel_size, self.max_distance, self.iterations = voxel_size, max_distance, iterations
        self.min_points = min_points
        self.pose = np.eye(4)
        self.velocity = np.eye(4)  # last relative motion
        self.previous: o3d.geometry.PointCloud | None = None
        self.previous_pose = np.eye(4)  # pose of `previous`; bad scans in between only predict

    def register_frame(self, scan: Scan) -> OdometryResult:
        points = scan.points[np.isfinite(scan.points).all(axis=1)]
        if len(points) < self.min_points:
            self.pose = self.pose @ self.velocity
            return OdometryResult(pose=self.pose.copy(), degenerate=True, min_eigenvalue=0.0)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
        cloud = cloud.voxel_down_sample(self.voxel_size)
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * self.voxel_size, max_nn=20))
        if self.previous is not None:
            guess = np.linalg.inv(self.previous_pose) @ self.pose @ self.velocity
            for distance in (self.max_distance, self.max_distance / 3):  # coarse, then fine
                guess = reg.registration_icp(cloud, self.previous, distance, guess,
                                             reg.TransformationEstimationPointToPlane(),
                                             reg.ICPConvergenceCriteria(max_iteration=self.iterations)).transformation
            pose = self.previous_pose @ np.asarray(guess)
            self.velocity = np.linalg.inv(self.pose) @ pose
            self.pose = pose
        self.previous, self.previous_pose = cloud, self.pose.copy()
        return OdometryResult(pose=self.pose.copy())

    # resume=true: the state between two scans as arrays (a checkpoint holds numbers and JSON only)
    def state_dict(self) -> dict:
        empty = np.zeros((0, 3))
        return {"pose": self.pose, "velocity": self.velocity, "previous_pose": self.previous_pose,
                "points": np.asarray(self.previous.points) if self.previous is not None else empty,
                "normals": np.asarray(self.previous.normals) if self.previous is not None else empty}

    def load_state_dict(self, state: dict) -> None:
        self.pose, self.velocity, self.previous_pose = (np.asarray(state[k], np.float64)
                                                        for k in ("pose", "velocity", "previous_pose"))
        self.previous = None
        if len(state["points"]):
            self.previous = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(state["points"])))
            self.previous.normals = o3d.utility.Vector3dVector(np.asarray(state["normals"]))
