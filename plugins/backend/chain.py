"""The no-optimisation baseline: poses from the odometry chain; loop edges are kept but unused."""

from __future__ import annotations

import numpy as np

from lcr_core.errors import DataError


class ChainBackend:
    """Backend plugin `chain`. A node reached by an odometry edge gets pose_i @ relative when the
    edge is added; a node without one keeps its initial pose."""

    optimizes = False

    def __init__(self) -> None:
        self._initial: dict[int, np.ndarray] = {}
        self._odometry: list[tuple[int, int, np.ndarray]] = []
        self.loops: list[tuple[int, int, np.ndarray]] = []
        self._poses: dict[int, np.ndarray] = {}

    def add_node(self, key: int, initial_pose: np.ndarray) -> None:
        key = int(key)
        if key in self._initial:
            raise DataError(f"chain: node {key} was added twice")
        pose = np.array(initial_pose, dtype=np.float64)
        if pose.shape != (4, 4):
            raise DataError(f"chain: initial pose of node {key} must be 4x4, got shape {pose.shape}")
        self._initial[key] = pose
        self._poses[key] = pose.copy()

    def _check(self, i: int, j: int, relative: np.ndarray, what: str) -> np.ndarray:
        for key in (i, j):
            if int(key) not in self._initial:
                raise DataError(f"chain: {what} edge {i}->{j} names node {key}, which was never added")
        rel = np.array(relative, dtype=np.float64)
        if rel.shape != (4, 4):
            raise DataError(f"chain: {what} {i}->{j} must be 4x4, got shape {rel.shape}")
        return rel

    def add_odometry(self, i: int, j: int, relative: np.ndarray, information: np.ndarray | None = None) -> None:
        rel = self._check(i, j, relative, "odometry")
        self._odometry.append((int(i), int(j), rel))
        self._poses[int(j)] = self._poses[int(i)] @ rel

    def add_loop(self, i: int, j: int, relative: np.ndarray, information: np.ndarray | None = None,
                 robust: bool = True) -> None:
        self.loops.append((int(i), int(j), self._check(i, j, relative, "loop")))

    def optimize(self) -> None:
        """Nothing to optimise: the chain is composed as odometry edges arrive."""

    def poses(self) -> dict[int, np.ndarray]:
        return {k: T.copy() for k, T in self._poses.items()}

    # ---- checkpoints (resume=true) ------------------------------------------------------------------
    def state_dict(self) -> dict:
        def edges(items):
            return {"keys": np.array([(i, j) for i, j, _ in items], np.int64).reshape(-1, 2),
                    "relative": np.array([T for *_, T in items], np.float64).reshape(-1, 4, 4)}

        return {"nodes": np.array(list(self._initial), np.int64),
                "initial": np.array(list(self._initial.values()), np.float64).reshape(-1, 4, 4),
                "poses": np.array([self._poses[k] for k in self._initial], np.float64).reshape(-1, 4, 4),
                "odometry": edges(self._odometry), "loops": edges(self.loops)}

    def load_state_dict(self, state: dict) -> None:
        def edges(part):
            return [(int(i), int(j), np.array(T, np.float64))
                    for (i, j), T in zip(part["keys"], part["relative"], strict=True)]

        nodes = [int(k) for k in state["nodes"]]
        self._initial = {k: np.array(T, np.float64) for k, T in zip(nodes, state["initial"], strict=True)}
        self._poses = {k: np.array(T, np.float64) for k, T in zip(nodes, state["poses"], strict=True)}
        self._odometry, self.loops = edges(state["odometry"]), edges(state["loops"])
