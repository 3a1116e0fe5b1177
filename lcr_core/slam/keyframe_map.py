"""The keyframes and the pose graph, shared by the three threads.

Two locks: `lock` guards the keyframes and their current poses and is only ever held briefly;
`_solve` serialises the backend, whose loop updates take long on a large graph (half a second at
5,000 keyframes). Tracking never waits for one: a keyframe it adds meanwhile takes its pose from the
poses known so far and enters the backend at the next chance. Lock order: `_solve`, then `lock`.
"""

from __future__ import annotations

import threading

import numpy as np

from lcr_core import se3
from lcr_core.interfaces import Backend, Retrieval
from lcr_core.slam import checkpoint
from lcr_core.slam.store import ScanStore, StoredKeyframe
from lcr_core.types import Keyframe, Scan


def edge_information(rotation_sigma: float, translation_sigma: float) -> np.ndarray:
    return np.diag([rotation_sigma**-2] * 3 + [translation_sigma**-2] * 3)


def _sqrt_parts(information: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Square root of an edge's translational covariance, and of its part above the smallest
    eigenvalue (zero for isotropic edges, sigma a a^T for a weak axis a). No information: the
    backend's default noise, unknown here; NaN switches the consistency test off."""
    if information is None:
        return np.full((3, 3), np.nan), np.full((3, 3), np.nan)
    vals, vecs = np.linalg.eigh(np.linalg.inv(information)[3:, 3:])
    vals = np.clip(vals, 0.0, None)
    return (vecs * np.sqrt(vals)) @ vecs.T, (vecs * np.sqrt(vals - vals[0])) @ vecs.T


class KeyframeMap:
    """`store`: where the keyframes made by `new_keyframe` keep their scans (None: in the keyframes)."""

    def __init__(self, backend: Backend, store: ScanStore | None = None) -> None:
        self.backend = backend
        self.store = store
        self.keyframes: list[Keyframe] = []
        self.lock = threading.RLock()
        self._solve = threading.Lock()
        self._descriptors: dict[tuple[int, int], np.ndarray] = {}
        self._poses: dict[int, np.ndarray] = {}  # every keyframe's current world pose
        # Keyframes not yet in the backend, oldest first: (id, previous id, relative, information).
        self._pending: list[tuple[int, int | None, np.ndarray | None, np.ndarray | None]] = []
        # Per keyframe, from the first, in the world frame: the odometry edges' translational
        # standard deviations (matrix square roots) summed linearly, i.e. as fully correlated errors
        # (drift and a tunnel's bias are systematic, not a random walk); the same for their
        # anisotropic part only (the weak-axis inflation of degenerated steps). For LoopCloser.
        self._chain_sigma: list[np.ndarray] = []
        self._chain_weak: list[np.ndarray] = []

    def restore_scans(self, read_scan) -> None:
        """After a resume: `read_scan(scan_index) -> Scan` gives each keyframe its scan again (into
        the store, which spills them as the budget requires)."""
        for i, kf in enumerate(self.keyframes):
            if self.store is not None and not isinstance(kf, StoredKeyframe):
                self.keyframes[i] = self.new_keyframe(kf.id, kf.scan_index, read_scan(kf.scan_index), kf.odom_pose,
                                                      kf.degenerate, kf.min_eigenvalue, kf.timestamp, kf.descriptor)
            elif kf.scan is None:
                kf.scan = read_scan(kf.scan_index)

    def new_keyframe(self, id: int, scan_index: int, scan: Scan, odom_pose: np.ndarray, degenerate: bool = False,
                     min_eigenvalue: float = float("nan"), timestamp: float = 0.0,
                     descriptor: np.ndarray | None = None) -> Keyframe:
        """A keyframe whose scan goes to the store (a plain Keyframe without one)."""
        args = (id, scan_index, scan, odom_pose, degenerate, min_eigenvalue, timestamp, descriptor)
        return StoredKeyframe(*args, store=self.store) if self.store is not None else Keyframe(*args)

    def add(self, kf: Keyframe, relative: np.ndarray | None, information: np.ndarray | None) -> np.ndarray:
        """Insert a keyframe chained to the previous one; returns its initial world pose."""
        with self.lock:
            if self.keyframes:
                prev = self.keyframes[-1]
                pose = self._poses[prev.id] @ relative
                sigma, weak = _sqrt_parts(information)
                R = prev.odom_pose[:3, :3]
                self._chain_sigma.append(self._chain_sigma[-1] + R @ sigma @ R.T)
                self._chain_weak.append(self._chain_weak[-1] + R @ weak @ R.T)
                self._pending.append((kf.id, prev.id, relative, information))
            else:
                pose = np.eye(4)
                self._chain_sigma.append(np.zeros((3, 3)))
                self._chain_weak.append(np.zeros((3, 3)))
                self._pending.append((kf.id, None, None, None))
            self.keyframes.append(kf)
            self._poses[kf.id] = pose
        self.flush(wait=False)
        return pose

    @property
    def updating(self) -> bool:
        """Whether the backend is busy now (a loop update, or pending keyframes being handed over)."""
        return self._solve.locked()

    def flush(self, wait: bool = True) -> bool:
        """Hand the pending keyframes to the backend; without `wait`, only if no update is running."""
        if not self._solve.acquire(blocking=wait):
            return False
        try:
            self._flush_locked()
        finally:
            self._solve.release()
        return True

    def _flush_locked(self) -> None:
        with self.lock:
            pending, self._pending = self._pending, []
            initial = {key: self._poses[key] for key, *_ in pending}
        for key, prev, relative, information in pending:
            self.backend.add_node(key, initial[key])
            if prev is not None:
                self.backend.add_odometry(prev, key, relative, information)

    def optimize(self) -> None:
        """Update the backend; then the poses of keyframes added meanwhile follow their predecessors'."""
        with self._solve:
            self._flush_locked()
            self._optimize_locked()

    def _optimize_locked(self) -> None:
        self.backend.optimize()
        estimate = self.backend.poses()
        with self.lock:
            self._poses.update(estimate)
            for key, prev, relative, _ in self._pending:
                if prev is not None:
                    self._poses[key] = self._poses[prev] @ relative

    def pose(self, key: int) -> np.ndarray:
        with self.lock:
            return self._poses[key]

    def add_constraint(self, i: int, j: int, relative: np.ndarray, information: np.ndarray,
                       robust: bool = True) -> None:
        with self._solve:
            self._flush_locked()
            self.backend.add_loop(i, j, relative, information, robust=robust)
            self._optimize_locked()

    def chain(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        """World-frame translational standard deviation (3x3, a matrix square root) the odometry edges
        between keyframes a and b add up to as systematic errors, and its weak-axis part."""
        lo, hi = sorted((a, b))
        return self._chain_sigma[hi] - self._chain_sigma[lo], self._chain_weak[hi] - self._chain_weak[lo]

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

    def descriptors_of(self, retrieval: Retrieval) -> dict[int, np.ndarray]:
        """The descriptors `retrieval` gave, by keyframe id (the keyframes it described)."""
        return {kf_id: desc for (kf_id, owner), desc in list(self._descriptors.items()) if owner == id(retrieval)}

    # ---- checkpoints (resume=true) -------------------------------------------------------------
    def state_dict(self, owners: dict[str, Retrieval]) -> dict:
        """Everything but the backend (a component of its own) and the scans (`restore_scans` reads them
        back): keyframe metadata, poses, the odometry chain's deviations, and the descriptors of the
        retrievals in `owners`, by a name that outlives this run (an object's id does not)."""
        self.flush()
        with self.lock:
            if self._pending:
                raise RuntimeError("keyframe map: keyframes still pending after a flush")
            ids = [kf.id for kf in self.keyframes]
            described = {}
            for name, retrieval in owners.items():
                descs = self.descriptors_of(retrieval)
                keys = sorted(descs)
                described[name] = {"ids": np.array(keys, np.int64),
                                   "descriptors": np.stack([descs[k] for k in keys]) if keys else np.zeros(0)}
            # A keyframe's descriptor is the one its first retrieval gave (describe): named, not copied.
            names = list(owners)
            first = [next((n for n, name in enumerate(names)
                           if self._descriptors.get((kf.id, id(owners[name]))) is kf.descriptor), -1)
                     for kf in self.keyframes]
            own = [kf for kf, n in zip(self.keyframes, first, strict=True) if n < 0 and kf.descriptor is not None]
            return {"keyframes": checkpoint.columns(self.keyframes, Keyframe, skip=("scan", "descriptor")),
                    "descriptor_of": {"owner": np.array(first, np.int64), "names": names,
                                      "ids": np.array([kf.id for kf in own], np.int64),
                                      "own": [np.asarray(kf.descriptor) for kf in own]},
                    "poses": checkpoint.stack([self._poses[k] for k in ids], (4, 4)),
                    "chain_sigma": checkpoint.stack(self._chain_sigma, (3, 3)),
                    "chain_weak": checkpoint.stack(self._chain_weak, (3, 3)), "descriptors": described}

    def load_state_dict(self, state: dict, owners: dict[str, Retrieval]) -> None:
        """Keyframes without scans (then `restore_scans`), for the retrievals in `owners`."""
        keyframes = checkpoint.rows(state["keyframes"], Keyframe, scan=None)
        poses, sigma, weak = (np.asarray(state[k], np.float64) for k in ("poses", "chain_sigma", "chain_weak"))
        if not len(keyframes) == len(poses) == len(sigma) == len(weak):
            raise ValueError(f"keyframe map: {len(keyframes)} keyframes, {len(poses)} poses, "
                             f"{len(sigma)} and {len(weak)} chain deviations")
        descriptors = {}
        for name, part in state["descriptors"].items():
            if name not in owners:
                raise ValueError(f"keyframe map: descriptors of {name!r}, which this run does not have")
            for key, desc in zip(part["ids"], part["descriptors"], strict=True):
                descriptors[(int(key), id(owners[name]))] = np.asarray(desc)
        of = state["descriptor_of"]
        own = dict(zip((int(k) for k in of["ids"]), of["own"], strict=True))
        for kf, n in zip(keyframes, np.asarray(of["owner"]), strict=True):
            kf.descriptor = descriptors.get((kf.id, id(owners[of["names"][n]]))) if n >= 0 else own.get(kf.id)
        with self.lock:
            self.keyframes = keyframes
            self._poses = {kf.id: np.array(T) for kf, T in zip(keyframes, poses, strict=True)}
            self._chain_sigma, self._chain_weak = list(sigma), list(weak)
            self._descriptors, self._pending = descriptors, []
