"""The keyframes and the pose graph, shared by the three threads behind one lock."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np

from lcr_core import se3
from lcr_core.interfaces import Backend, Retrieval
from lcr_core.types import Keyframe


def edge_information(rotation_sigma: float, translation_sigma: float) -> np.ndarray:
    return np.diag([rotation_sigma**-2] * 3 + [translation_sigma**-2] * 3)


class KeyframeMap:
    def __init__(self, backend: Backend) -> None:
        self.backend = backend
        self.keyframes: list[Keyframe] = []
        self.lock = threading.RLock()
        self._descriptors: dict[tuple[int, int], np.ndarray] = {}
        self._cache: dict[int, np.ndarray] | None = None
        # Per keyframe, from the first: the odometry edges' translational covariance summed in the
        # world frame, and the path length (for LoopCloser's consistency test).
        self._chain_cov: list[np.ndarray] = []
        self._chain_length: list[float] = []

    def __getstate__(self) -> dict:
        # Scans stay out of checkpoints (megabytes each): `restore_scans` reads them back.
        state = self.__dict__.copy()
        del state["lock"]
        state["keyframes"] = [dataclasses.replace(kf, scan=None) for kf in self.keyframes]
        return state

    def restore_scans(self, read_scan) -> None:
        """After a resume: `read_scan(scan_index) -> Scan` gives each keyframe its scan again."""
        for kf in self.keyframes:
            if kf.scan is None:
                kf.scan = read_scan(kf.scan_index)

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.lock = threading.RLock()

    def add(self, kf: Keyframe, relative: np.ndarray | None, information: np.ndarray | None) -> np.ndarray:
        """Insert a keyframe chained to the previous one; returns its initial world pose."""
        with self.lock:
            if self.keyframes:
                prev = self.keyframes[-1]
                pose = self.pose(prev.id) @ relative
                self.backend.add_node(kf.id, pose)
                self.backend.add_odometry(prev.id, kf.id, relative, information)
                # No information: the backend's default noise, unknown here; NaN turns the test off.
                cov = np.linalg.inv(information)[3:, 3:] if information is not None else np.full((3, 3), np.nan)
                R = prev.odom_pose[:3, :3]
                self._chain_cov.append(self._chain_cov[-1] + R @ cov @ R.T)
                self._chain_length.append(self._chain_length[-1] + float(np.linalg.norm(relative[:3, 3])))
            else:
                pose = np.eye(4)
                self.backend.add_node(kf.id, pose)
                self._chain_cov.append(np.zeros((3, 3)))
                self._chain_length.append(0.0)
            self.keyframes.append(kf)
            self._cache = None
            return pose

    def pose(self, key: int) -> np.ndarray:
        with self.lock:
            if self._cache is None:
                self._cache = self.backend.poses()
            return self._cache[key]

    def add_constraint(self, i: int, j: int, relative: np.ndarray, information: np.ndarray) -> None:
        with self.lock:
            self.backend.add_loop(i, j, relative, information)
            self.backend.optimize()
            self._cache = None

    def chain(self, a: int, b: int) -> tuple[np.ndarray, float]:
        """World-frame translational covariance the odometry edges between keyframes a and b add up
        to (weak-axis inflation included), and the path length between them."""
        lo, hi = sorted((a, b))
        return self._chain_cov[hi] - self._chain_cov[lo], self._chain_length[hi] - self._chain_length[lo]

    def relative_estimate(self, source: Keyframe, target: Keyframe) -> np.ndarray:
        """Current estimate of the transform taking source points into the target frame."""
        with self.lock:
            return se3.invert(self.pose(target.id)) @ self.pose(source.id)

    def last_non_degenerate(self, before: int) -> Keyframe | None:
        with self.lock:
            for kf in reversed(self.keyframes[:before]):
                if not kf.degenerate:
                    return kf
        return None

    def describe(self, kf: Keyframe, retrieval: Retrieval) -> np.ndarray:
        # A keyframe is described once even when relocalization and loop closing share a retrieval.
        key = (kf.id, id(retrieval))
        if key not in self._descriptors:
            self._descriptors[key] = retrieval.describe(kf.scan)
            if kf.descriptor is None:
                kf.descriptor = self._descriptors[key]
        return self._descriptors[key]
