"""One Protocol per component kind. The SLAM system knows components only through these."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from lcr_core.types import OdometryResult, RegistrationResult, RetrievalHit, Scan


@runtime_checkable
class Odometry(Protocol):
    """Scan-to-map tracking: one call per scan, in order.

    Optional pipelining (A-LOAM runs its feature extraction as a node of its own): an odometry may
    also define `prepare(scan) -> object`, a pure function of the scan that is safe to call from
    another thread; the tracking loop then runs it for the next scan while the current one is being
    registered, and calls `register_frame(scan, prepared=<its result>)`.
    """

    def register_frame(self, scan: Scan) -> OdometryResult: ...


@runtime_checkable
class Retrieval(Protocol):
    """Place recognition: describe scans, keep a database, query it."""

    def describe(self, scan: Scan) -> np.ndarray: ...

    def add(self, key: int, descriptor: np.ndarray) -> None: ...

    def query(self, descriptor: np.ndarray, k: int = 1, exclude_recent: int = 0) -> list[RetrievalHit]:
        """Nearest keys, closest first; the `exclude_recent` most recently added keys are skipped."""
        ...


@runtime_checkable
class Registration(Protocol):
    """Pairwise registration: the transform taking source points into the target frame."""

    def register(
        self, source: Scan, target: Scan, initial: np.ndarray | None = None
    ) -> RegistrationResult: ...


@runtime_checkable
class Backend(Protocol):
    """A pose graph. Keys are keyframe ids; transforms are relative poses T_i^-1 T_j."""

    def add_node(self, key: int, initial_pose: np.ndarray) -> None: ...

    def add_odometry(self, i: int, j: int, relative: np.ndarray, information: np.ndarray | None = None) -> None: ...

    def add_loop(self, i: int, j: int, relative: np.ndarray, information: np.ndarray | None = None,
                 robust: bool = True) -> None:
        """robust=False: the caller found the loop's correction explained by degenerated odometry
        edges (a tunnel's slip), which a robust kernel would take for an outlier and shrink."""
        ...

    def optimize(self) -> None: ...

    def poses(self) -> dict[int, np.ndarray]: ...


@runtime_checkable
class Dataset(Protocol):
    """An ordered sequence of scans, with ground truth in the LiDAR frame when known."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Scan: ...

    def ground_truth(self) -> np.ndarray | None:
        """(N, 4, 4) LiDAR-frame poses, or None."""
        ...

    def to_output_convention(self, poses: np.ndarray) -> np.ndarray:
        """Map (N, 4, 4) LiDAR-frame poses into the convention of the dataset's ground-truth file."""
        ...


@runtime_checkable
class Stateful(Protocol):
    """Optional, for `resume=true` (lcr_core/slam/checkpoint.py): an odometry, backend or retrieval
    that carries state from one scan to the next gives it as plain data, a dict of numpy arrays and
    JSON values (nested dicts and lists of them), and takes it back into an instance built from the
    same config. A component without these methods runs, but its SLAM runs write no checkpoint.
    Registrations are pairwise functions of their inputs and need none."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


KINDS: dict[str, type] = {
    "odometry": Odometry,
    "retrieval": Retrieval,
    "registration": Registration,
    "backend": Backend,
    "dataset": Dataset,
}
