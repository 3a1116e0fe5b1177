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

NAN = float("nan")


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
    # The rule that decided: accepted | accepted:relative | accepted:pairwise, or why it was rejected:
    # score | degenerate | inconsistent | unconfirmed (relative, no pairwise consistent partner yet)
    reason: str = ""
    relative_score: float = NAN  # score / reference_score, when the relative rule was consulted
    reference_score: float = NAN  # the query keyframe's score against its previous keyframe
    discrepancy_sigmas: float = NAN  # consistency with the odometry, when tested
    pairwise_sigmas: float = NAN  # against the partner that confirmed it (pairwise rule)


class ReferenceScores:
    """What a keyframe scores against its previous keyframe, registered from the odometry's estimate:
    the score this sensor gives a true match at this place, to judge a candidate's score by. Computed
    once per keyframe, and only when a rule asks."""

    def __init__(self, registration: Registration, kmap: KeyframeMap) -> None:
        self.registration, self.kmap = registration, kmap
        self.scores: dict[int, float] = {}

    def __call__(self, kf: Keyframe) -> float:
        if kf.id not in self.scores:
            if kf.id == 0:
                self.scores[kf.id] = NAN
            else:
                prev = self.kmap.keyframes[kf.id - 1]
                result = self.registration.register(kf.scan, prev.scan, self.kmap.relative_estimate(kf, prev))
                self.scores[kf.id] = float(result.score)
        return self.scores[kf.id]

    def state_dict(self) -> dict:
        keys = sorted(self.scores)
        return {"ids": np.array(keys, np.int64), "scores": np.array([self.scores[k] for k in keys], np.float64)}

    def load_state_dict(self, state: dict) -> None:
        self.scores = {int(k): float(v) for k, v in zip(state["ids"], state["scores"], strict=True)}


def relative_rule(score: float, reference: float, share: float, floor: float) -> tuple[bool, float]:
    """(passes, ratio): score at least `floor` and at least `share` of a positive reference."""
    ratio = score / reference if reference == reference and reference > 0 else NAN
    return bool(score >= floor and ratio == ratio and ratio >= share), ratio


def degenerate(result: RegistrationResult, max_degeneracy: float) -> bool:
    """The aligned pair's lambda_min is below `max_degeneracy` (0: no test): a tunnel section aligns
    with any other along its axis."""
    lam = result.min_eigenvalue
    return max_degeneracy > 0 and lam == lam and lam < max_degeneracy


@dataclass
class _Loop:
    """A loop kept for the pairwise test (its keyframes and transform are the record's): accepted, or
    waiting for a partner."""

    record: LoopRecord
    robust: bool
    waiting: bool


class LoopCloser:
    def __init__(self, settings: LoopClosingSettings, retrieval: Retrieval, registration: Registration,
                 kmap: KeyframeMap) -> None:
        self.settings, self.retrieval, self.registration, self.kmap = settings, retrieval, registration, kmap
        self.last_time = -float("inf")
        self.reference = ReferenceScores(registration, kmap)
        self._recent: list[_Loop] = []  # loops within pairwise_window keyframes, for the pairwise rule

    def verify(self, result: RegistrationResult) -> bool:
        """Reliability score, and no degenerate alignment: aliased tunnel sections pass RMSE tests."""
        return not self._rejection(result)

    def _rejection(self, result: RegistrationResult) -> str:
        if result.score < self.settings.min_score:
            return "score"
        return "degenerate" if degenerate(result, self.settings.max_degeneracy) else ""

    def _score_rule(self, kf: Keyframe, result: RegistrationResult, record: LoopRecord) -> str:
        """The rule the score passes (accepted | accepted:relative), or "score"."""
        s = self.settings
        if result.score >= s.min_score:
            return "accepted"
        if s.relative_score <= 0 or result.score < s.relative_floor:
            return "score"
        record.reference_score = self.reference(kf)
        passes, record.relative_score = relative_rule(result.score, record.reference_score, s.relative_score,
                                                      s.relative_floor)
        return "accepted:relative" if passes else "score"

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

    def pairwise(self, a: tuple[int, int, np.ndarray], b: tuple[int, int, np.ndarray]) -> float:
        """Sigmas by which two loops (query i, match j, transform i -> j) disagree: the odometry from i
        to i' followed into j's frame by loop a, against the odometry from j to j' followed by loop b,
        both ending at i'. Raw odometry, not the graph, so one loop's correction cannot vouch for
        another; the translation's sigma is what the two odometry chains add up to, plus both loops'
        own; the rotation's is both loops' own (a window's heading drift is far smaller). The larger
        of the two."""
        (i, j, Ta), (i2, j2, Tb) = a, b
        odom = [self.kmap.keyframes[k].odom_pose for k in (i, j, i2, j2)]
        via_a = Ta @ se3.invert(odom[0]) @ odom[2]
        via_b = se3.invert(odom[1]) @ odom[3] @ Tb
        e = odom[1][:3, :3] @ (via_a[:3, 3] - via_b[:3, 3])  # the chains' (world) frame
        si, _ = self.kmap.chain(i, i2)
        sj, _ = self.kmap.chain(j, j2)
        if not (np.isfinite(si).all() and np.isfinite(sj).all()):
            return float("inf")  # no information to test against: no confirmation either
        cov = si @ si.T + sj @ sj.T + 2.0 * self.settings.translation_sigma**2 * np.eye(3)
        cos = np.clip((np.trace(via_a[:3, :3].T @ via_b[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
        rotation = float(np.arccos(cos)) / (np.sqrt(2.0) * self.settings.rotation_sigma)
        return max(float(np.sqrt(e @ np.linalg.solve(cov, e))), rotation)

    def _initial(self, kf: Keyframe, match: Keyframe, hit: RetrievalHit) -> np.ndarray | None:
        mode = self.settings.initial_guess
        if mode == "estimate":
            return self.kmap.relative_estimate(kf, match)
        if mode == "yaw" and hit.yaw is not None:
            return se3.make(se3.rot_z(hit.yaw))
        return None

    def _add(self, loop: _Loop) -> None:
        info = edge_information(self.settings.rotation_sigma, self.settings.translation_sigma)
        r = loop.record
        self.kmap.add_constraint(r.match_keyframe, r.query_keyframe, r.transform, info, robust=loop.robust)

    def _confirm(self, loop: _Loop) -> None:
        """Pairwise rule: a waiting loop enters with its consistent partners (of other queries), and
        waiting partners with it; an accepted loop confirms the waiting ones it agrees with."""
        s = self.settings
        query = loop.record.query_keyframe
        self._recent = [o for o in self._recent if query - o.record.query_keyframe <= s.pairwise_window]
        partners = []
        for other in self._recent:
            # Two candidates of one query are one piece of evidence: an aliased place gives its
            # neighbours as well, all alike wrong.
            if (other.waiting or loop.waiting) and other.record.query_keyframe != query:
                a, b = other.record, loop.record
                sigmas = self.pairwise((a.query_keyframe, a.match_keyframe, a.transform),
                                       (b.query_keyframe, b.match_keyframe, b.transform))
                if sigmas <= s.pairwise_sigmas:
                    partners.append((other, sigmas))
        if loop.waiting and partners:
            loop.waiting = False
            loop.record.accepted, loop.record.reason = True, "accepted:pairwise"
            loop.record.pairwise_sigmas = min(p[1] for p in partners)
            self._add(loop)
        if not loop.waiting:
            for other, sigmas in partners:
                if other.waiting:
                    other.waiting = False
                    other.record.accepted, other.record.reason = True, "accepted:pairwise"
                    other.record.pairwise_sigmas = sigmas
                    self._add(other)
        self._recent.append(loop)

    def _verify(self, kf: Keyframe, match: Keyframe, hit: RetrievalHit, start: float) -> LoopRecord:
        result = self.registration.register(kf.scan, match.scan, self._initial(kf, match, hit))
        T = np.asarray(result.transform)
        record = LoopRecord(kf.id, match.id, kf.scan_index, match.scan_index, float(hit.distance),
                            float(result.score), False, T, float(result.min_eigenvalue), 0.0)
        rule, robust = self._score_rule(kf, result, record), True
        if rule != "score" and degenerate(result, self.settings.max_degeneracy):
            rule = "degenerate"
        gate = self.settings.max_discrepancy_sigmas
        if rule.startswith("accepted") and gate > 0:
            total, weak = self.discrepancy(kf, match, T)
            record.discrepancy_sigmas = total
            rule = "inconsistent" if total > gate else rule
            # A correction the degenerated edges alone explain (a tunnel's slip, tens of
            # metres) enters without the robust kernel, which would take it for an outlier.
            robust = weak > gate
        pairwise = self.settings.pairwise_sigmas > 0
        waiting = pairwise and rule == "accepted:relative"
        record.reason = "unconfirmed" if waiting else rule
        record.accepted = rule.startswith("accepted") and not waiting
        loop = _Loop(record, robust, waiting)
        if record.accepted:
            self._add(loop)
        if pairwise and rule.startswith("accepted"):
            self._confirm(loop)
        record.seconds = time.perf_counter() - start
        return record

    def state_dict(self, records: list[LoopRecord]) -> dict:
        """`records`: the run's loop records, among which are those of the loops the pairwise rule keeps
        (a waiting one is accepted later through its record: the checkpoint keeps them one object)."""
        position = {id(r): i for i, r in enumerate(records)}
        return {"last_time": self.last_time, "reference": self.reference.state_dict(),
                "recent": np.array([position[id(o.record)] for o in self._recent], np.int64),
                "recent_robust": np.array([o.robust for o in self._recent], bool),
                "recent_waiting": np.array([o.waiting for o in self._recent], bool)}

    def load_state_dict(self, state: dict, records: list[LoopRecord]) -> None:
        self.last_time = float(state["last_time"])
        self.reference.load_state_dict(state["reference"])
        self._recent = [_Loop(records[int(i)], bool(r), bool(w)) for i, r, w in
                        zip(state["recent"], state["recent_robust"], state["recent_waiting"], strict=True)]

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
                records.append(self._verify(kf, self.kmap.keyframes[hit.key], hit, time.perf_counter()))
        self.retrieval.add(kf.id, descriptor)
        return records
