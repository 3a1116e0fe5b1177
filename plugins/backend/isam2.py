"""Incremental pose-graph optimisation with GTSAM's iSAM2."""

from __future__ import annotations

import gtsam
import numpy as np

from lcr_core import se3
from lcr_core.errors import ConfigError, DataError


def to_pose3(T: np.ndarray, what: str) -> gtsam.Pose3:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise DataError(f"isam2: {what} must be a finite 4x4 matrix, got shape {T.shape}")
    return gtsam.Pose3(gtsam.Rot3(se3.orthonormalize(T[:3, :3])), gtsam.Point3(*T[:3, 3]))


def _diagonal(rotation: float, translation: float, what: str) -> gtsam.noiseModel.Base:
    if rotation <= 0 or translation <= 0:
        raise ConfigError(f"isam2: {what} sigmas must be > 0, got rotation={rotation}, translation={translation}")
    # GTSAM's Pose3 tangent order: rotation first, then translation.
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([rotation] * 3 + [translation] * 3))


def _information(information: np.ndarray, what: str) -> gtsam.noiseModel.Base:
    info = np.asarray(information, dtype=np.float64)
    if info.shape != (6, 6) or not np.all(np.isfinite(info)):
        raise DataError(f"isam2: {what} information must be a finite 6x6 matrix, got shape {info.shape}")
    info = 0.5 * (info + info.T)
    if np.linalg.eigvalsh(info)[0] <= 0:
        raise DataError(f"isam2: {what} information must be positive definite")
    return gtsam.noiseModel.Gaussian.Information(info)


class ISAM2Backend:
    """Backend plugin `isam2`. Keys are keyframe ids; `relative` = inv(T_i) @ T_j.

    Sigmas are radians and metres. An edge's 6x6 `information` (rotation first, then translation),
    when given, replaces the configured noise. Loop edges get a Cauchy kernel of width `loop_robust_k`
    (in sigmas; 0 disables it) so that a wrong loop pulls far less than a right one.
    """

    optimizes = True

    def __init__(self, prior_rotation_sigma: float = 1e-3, prior_translation_sigma: float = 1e-3,
                 odometry_rotation_sigma: float = 0.01, odometry_translation_sigma: float = 0.1,
                 loop_rotation_sigma: float = 0.05, loop_translation_sigma: float = 0.3,
                 loop_robust_k: float = 3.0, extra_updates_after_loop: int = 3,
                 relinearize_threshold: float = 0.1, relinearize_skip: int = 1, factorization: str = "QR") -> None:
        self.prior_noise = _diagonal(prior_rotation_sigma, prior_translation_sigma, "prior")
        self.odometry_noise = _diagonal(odometry_rotation_sigma, odometry_translation_sigma, "odometry")
        self.loop_noise = _diagonal(loop_rotation_sigma, loop_translation_sigma, "loop")
        if loop_robust_k < 0 or extra_updates_after_loop < 0:
            raise ConfigError(f"isam2: loop_robust_k and extra_updates_after_loop must be >= 0, got "
                              f"{loop_robust_k}, {extra_updates_after_loop}")
        self.loop_robust_k, self.extra_updates_after_loop = loop_robust_k, extra_updates_after_loop
        if factorization not in ("QR", "CHOLESKY"):
            raise ConfigError(f"isam2.factorization must be QR or CHOLESKY, got {factorization!r}")
        # QR: Cholesky reported long degenerate chains (tunnels, 10 m weak-axis sigmas) as indeterminate.
        self._params = (relinearize_threshold, relinearize_skip, factorization)
        self.isam = self._new_isam()
        self._all_factors = gtsam.NonlinearFactorGraph()  # everything so far, to rebuild after a resume
        self._graph = gtsam.NonlinearFactorGraph()
        self._values = gtsam.Values()
        self._initial: dict[int, np.ndarray] = {}
        self._estimate: dict[int, np.ndarray] | None = {}
        self._pending_loop = False
        self.loops: list[tuple[int, int]] = []

    def _new_isam(self) -> gtsam.ISAM2:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self._params[0])
        params.relinearizeSkip = self._params[1]
        params.setFactorization(self._params[2])
        return gtsam.ISAM2(params)

    def __getstate__(self) -> dict:
        """ISAM2 itself cannot be pickled: keep every factor and the current estimate instead."""
        state = self.__dict__.copy()
        del state["isam"]
        estimate = self.isam.calculateEstimate() if self.isam.size() else gtsam.Values()
        state["_resume_estimate"] = estimate
        return state

    def __setstate__(self, state: dict) -> None:
        estimate = state.pop("_resume_estimate")
        self.__dict__.update(state)
        self.isam = self._new_isam()
        if estimate.size():
            # Linearised at the saved estimate, the rebuilt solver continues from the same solution.
            done = gtsam.NonlinearFactorGraph()
            for i in range(self._all_factors.size() - self._graph.size()):
                done.add(self._all_factors.at(i))
            self.isam.update(done, estimate)

    def add_node(self, key: int, initial_pose: np.ndarray) -> None:
        key = int(key)
        if key in self._initial:
            raise DataError(f"isam2: node {key} was added twice")
        self._values.insert(key, to_pose3(initial_pose, f"initial pose of node {key}"))
        if not self._initial:
            prior = gtsam.PriorFactorPose3(key, to_pose3(initial_pose, "prior"), self.prior_noise)
            self._graph.add(prior)
            self._all_factors.add(prior)
        self._initial[key] = np.array(initial_pose, dtype=np.float64)

    def _edge(self, i: int, j: int, relative: np.ndarray, noise: gtsam.noiseModel.Base, what: str) -> None:
        for key in (i, j):
            if int(key) not in self._initial:
                raise DataError(f"isam2: {what} edge {i}->{j} names node {key}, which was never added")
        factor = gtsam.BetweenFactorPose3(int(i), int(j), to_pose3(relative, f"{what} {i}->{j}"), noise)
        self._graph.add(factor)
        self._all_factors.add(factor)

    def add_odometry(self, i: int, j: int, relative: np.ndarray, information: np.ndarray | None = None) -> None:
        noise = self.odometry_noise if information is None else _information(information, f"odometry {i}->{j}")
        self._edge(i, j, relative, noise, "odometry")

    def add_loop(self, i: int, j: int, relative: np.ndarray, information: np.ndarray | None = None,
                 robust: bool = True) -> None:
        noise = self.loop_noise if information is None else _information(information, f"loop {i}->{j}")
        if robust and self.loop_robust_k > 0:
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(self.loop_robust_k), noise)
        self._edge(i, j, relative, noise, "loop")
        self._pending_loop = True
        self.loops.append((int(i), int(j)))

    def optimize(self) -> None:
        if self._graph.size() == 0 and self._values.size() == 0:
            return
        self.isam.update(self._graph, self._values)
        if self._pending_loop:
            # One update relinearises once; a loop moves many poses far, so iterate a little more,
            # while some pose still moves by the relinearisation threshold (below it an update would
            # relinearise nothing: the same estimate at the price of a pass over the graph).
            for _ in range(self.extra_updates_after_loop):
                delta = self.isam.getDelta().vector()
                if delta.size == 0 or np.abs(delta).max() < self._params[0]:
                    break
                self.isam.update()
        self._graph = gtsam.NonlinearFactorGraph()
        self._values = gtsam.Values()
        self._pending_loop = False
        self._estimate = None  # reading every pose is O(n): done lazily in poses()

    def poses(self) -> dict[int, np.ndarray]:
        """Optimised poses; nodes added since the last optimize() keep their initial pose."""
        if self._estimate is None:
            values = self.isam.calculateEstimate()
            self._estimate = {int(k): values.atPose3(k).matrix() for k in values.keys()}
        return {k: self._estimate.get(k, T).copy() for k, T in self._initial.items()}

    def pose(self, key: int) -> np.ndarray:
        """One node's current estimate without reading the whole graph."""
        key = int(key)
        if key not in self._initial:
            raise DataError(f"isam2: node {key} was never added")
        if self._estimate is not None:
            return self._estimate.get(key, self._initial[key]).copy()
        if self._values.exists(key):
            return self._initial[key].copy()
        return self.isam.calculateEstimatePose3(key).matrix()
