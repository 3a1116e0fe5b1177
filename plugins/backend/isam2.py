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
        # Every factor as numbers (kind, keys, measurement, information or None, robust), oldest first:
        # what a checkpoint stores to rebuild the solver (GTSAM's own serialisation would be code to trust).
        self._factors: list[tuple[str, int, int, np.ndarray, np.ndarray | None, bool]] = []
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

    def add_node(self, key: int, initial_pose: np.ndarray) -> None:
        key = int(key)
        if key in self._initial:
            raise DataError(f"isam2: node {key} was added twice")
        self._values.insert(key, to_pose3(initial_pose, f"initial pose of node {key}"))
        if not self._initial:
            self._add_factor(("prior", key, key, np.array(initial_pose, dtype=np.float64), None, False))
        self._initial[key] = np.array(initial_pose, dtype=np.float64)

    def _factor(self, kind: str, i: int, j: int, measured: np.ndarray, information: np.ndarray | None,
                robust: bool) -> gtsam.NonlinearFactor:
        if kind == "prior":
            return gtsam.PriorFactorPose3(i, to_pose3(measured, "prior"), self.prior_noise)
        default = self.odometry_noise if kind == "odometry" else self.loop_noise
        noise = default if information is None else _information(information, f"{kind} {i}->{j}")
        if kind == "loop" and robust and self.loop_robust_k > 0:
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(self.loop_robust_k), noise)
        return gtsam.BetweenFactorPose3(i, j, to_pose3(measured, f"{kind} {i}->{j}"), noise)

    def _add_factor(self, record: tuple) -> None:
        self._graph.add(self._factor(*record))
        self._factors.append(record)

    def _edge(self, kind: str, i: int, j: int, relative: np.ndarray, information: np.ndarray | None,
              robust: bool) -> None:
        for key in (i, j):
            if int(key) not in self._initial:
                raise DataError(f"isam2: {kind} edge {i}->{j} names node {key}, which was never added")
        info = None if information is None else np.array(information, dtype=np.float64)
        self._add_factor((kind, int(i), int(j), np.array(relative, dtype=np.float64), info, bool(robust)))

    def add_odometry(self, i: int, j: int, relative: np.ndarray, information: np.ndarray | None = None) -> None:
        self._edge("odometry", i, j, relative, information, False)

    def add_loop(self, i: int, j: int, relative: np.ndarray, information: np.ndarray | None = None,
                 robust: bool = True) -> None:
        self._edge("loop", i, j, relative, information, robust)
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

    # ---- checkpoints (resume=true) ------------------------------------------------------------------
    _KINDS = ("prior", "odometry", "loop")

    def state_dict(self) -> dict:
        """Every factor and node as numbers, the nodes not yet optimised, and the solver's linearisation
        point (its estimate is that plus the step it solved for, which the rebuilt solver solves again)."""
        done = self.isam.getLinearizationPoint() if self.isam.size() else gtsam.Values()
        estimate = sorted(int(k) for k in done.keys())
        info = [f[4] if f[4] is not None else np.full((6, 6), np.nan) for f in self._factors]
        return {
            "kind": np.array([self._KINDS.index(f[0]) for f in self._factors], np.int8),
            "keys": np.array([(f[1], f[2]) for f in self._factors], np.int64).reshape(-1, 2),
            "measured": np.array([f[3] for f in self._factors], np.float64).reshape(-1, 4, 4),
            "information": np.array(info, np.float64).reshape(-1, 6, 6),
            "robust": np.array([f[5] for f in self._factors], bool),
            "pending_factors": int(self._graph.size()),
            "nodes": np.array(list(self._initial), np.int64),
            "initial": np.array(list(self._initial.values()), np.float64).reshape(-1, 4, 4),
            "pending_nodes": np.array([int(k) for k in self._values.keys()], np.int64),
            "estimate_keys": np.array(estimate, np.int64),
            "estimate": np.array([done.atPose3(k).matrix() for k in estimate], np.float64).reshape(-1, 4, 4),
            "pending_loop": self._pending_loop,
            "loops": np.array(self.loops, np.int64).reshape(-1, 2),
        }

    def load_state_dict(self, state: dict) -> None:
        """Rebuild the solver from the factors: those optimised before the checkpoint enter at once,
        linearised where the saved solver had them, so it solves the same linear system and continues
        from the same solution; the others wait for the next optimize(), as they did."""
        kinds, keys = np.asarray(state["kind"]), np.asarray(state["keys"])
        factors = []
        for n, kind in enumerate(kinds):
            info = np.asarray(state["information"][n])
            factors.append((self._KINDS[int(kind)], int(keys[n, 0]), int(keys[n, 1]),
                            np.asarray(state["measured"][n], np.float64),
                            None if np.isnan(info).all() else info, bool(state["robust"][n])))
        pending = int(state["pending_factors"])
        if not 0 <= pending <= len(factors):
            raise ValueError(f"isam2: {pending} pending factors of {len(factors)}")
        self.isam = self._new_isam()
        self._factors, self._graph = [], gtsam.NonlinearFactorGraph()
        done = gtsam.NonlinearFactorGraph()
        for record in factors[:len(factors) - pending]:
            done.add(self._factor(*record))
            self._factors.append(record)
        estimate = gtsam.Values()
        for key, T in zip(state["estimate_keys"], state["estimate"], strict=True):
            estimate.insert(int(key), to_pose3(T, f"estimate of node {key}"))
        if estimate.size():
            self.isam.update(done, estimate)
        for record in factors[len(factors) - pending:]:
            self._add_factor(record)
        self._initial = {int(k): np.array(T, np.float64) for k, T in zip(state["nodes"], state["initial"], strict=True)}
        self._values = gtsam.Values()
        for key in state["pending_nodes"]:
            self._values.insert(int(key), to_pose3(self._initial[int(key)], f"initial pose of node {key}"))
        self._estimate = None
        self._pending_loop = bool(state["pending_loop"])
        self.loops = [(int(i), int(j)) for i, j in np.asarray(state["loops"])]
