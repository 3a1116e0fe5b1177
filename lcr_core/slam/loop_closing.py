"""Loop closing: every keyframe queries the map, candidates are registered and verified."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from lcr_core import se3
from lcr_core.interfaces import Registration, Retrieval
from lcr_core.slam.keyframe_map import KeyframeMap, edge_information
from lcr_core.slam.settings import LoopClosingSettings
from lcr_core.types import Keyframe, RegistrationResult, RetrievalHit


@dataclass
class LoopRecord:
    query_keyframe: int
    match_keyframe: int
    query: int  # scan index
    match: int  # scan index
    distance: float
    score: float
    accepted: bool
    transform: np.ndarray  # query LiDAR frame -> match LiDAR frame
    min_eigenvalue: float
    seconds: float
    reason: str = ""  # why a candidate was rejected: score | degenerate | inconsistent


class LoopCloser:
    def __init__(self, settings: LoopClosingSettings, retrieval: Retrieval, registration: Registration,
                 kmap: KeyframeMap) -> None:
        self.settings, self.retrieval, self.registration, self.kmap = settings, retrieval, registration, kmap
        self.last_time = -float("inf")

    def verify(self, result: RegistrationResult) -> bool:
        """Reliability score, and no degenerate alignment: aliased tunnel sections pass RMSE tests."""
        return not self._rejection(result)

    def _rejection(self, result: RegistrationResult) -> str:
        lam = result.min_eigenvalue
        if result.score < self.settings.min_score:
            return "score"
        if self.settings.max_degeneracy > 0 and lam == lam and lam < self.settings.max_degeneracy:
            return "degenerate"
        return ""

    def discrepancy(self, kf: Keyframe, match: Keyframe, transform: np.ndarray) -> tuple[float, float]:
        """Mahalanobis distances (sigmas) between where the loop and the graph put the query keyframe:
        in the standard deviation the odometry edges between the two add up to (systematically:
        drift and a tunnel's bias accumulate linearly), and in its weak-axis part alone."""
        with self.kmap.lock:
            measured = self.kmap.pose(match.id) @ transform
            e = measured[:3, 3] - self.kmap.pose(kf.id)[:3, 3]
            sigma, weak = self.kmap.chain(match.id, kf.id)
        if not np.isfinite(sigma).all():  # an edge without information: no test, the robust kernel decides
            return 0.0, float("inf")
        noise = self.settings.translation_sigma**2 * np.eye(3)
        return tuple(float(np.sqrt(e @ np.linalg.solve(S @ S.T + noise, e))) for S in (sigma, weak))

    def _initial(self, kf: Keyframe, match: Keyframe, hit: RetrievalHit) -> np.ndarray | None:
        mode = self.settings.initial_guess
        if mode == "estimate":
            return self.kmap.relative_estimate(kf, match)
        if mode == "yaw" and hit.yaw is not None:
            return se3.make(se3.rot_z(hit.yaw))
        return None

    def __call__(self, kf: Keyframe) -> list[LoopRecord]:
        records: list[LoopRecord] = []
        due = self.settings.rate_hz <= 0 or kf.timestamp - self.last_time >= 1.0 / self.settings.rate_hz
        if not due and not self.settings.describe_every_keyframe:
            return records  # the database holds the keyframes this thread processed, at its rate
        descriptor = self.kmap.describe(kf, self.retrieval)
        if due:
            self.last_time = kf.timestamp
            hits = self.retrieval.query(descriptor, k=self.settings.top_k,
                                        exclude_recent=self.settings.exclude_recent)
            for hit in hits:
                if hit.distance >= self.settings.rho_s:
                    continue
                match = self.kmap.keyframes[hit.key]
                start = time.perf_counter()
                result = self.registration.register(kf.scan, match.scan, self._initial(kf, match, hit))
                reason, robust = self._rejection(result), True
                gate = self.settings.max_discrepancy_sigmas
                if not reason and gate > 0:
                    total, weak = self.discrepancy(kf, match, np.asarray(result.transform))
                    reason = "inconsistent" if total > gate else ""
                    # A correction the degenerated edges alone explain (a tunnel's slip, tens of
                    # metres) enters without the robust kernel, which would take it for an outlier.
                    robust = weak > gate
                accepted = not reason
                if accepted:
                    info = edge_information(self.settings.rotation_sigma, self.settings.translation_sigma)
                    self.kmap.add_constraint(match.id, kf.id, result.transform, info, robust=robust)
                records.append(LoopRecord(kf.id, match.id, kf.scan_index, match.scan_index, float(hit.distance),
                                          float(result.score), accepted, np.asarray(result.transform),
                                          float(result.min_eigenvalue), time.perf_counter() - start, reason))
        self.retrieval.add(kf.id, descriptor)
        return records
