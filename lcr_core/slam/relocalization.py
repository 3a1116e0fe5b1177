"""Relocalization: degenerated keyframes registered against the map (the paper's thread)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from lcr_core import se3
from lcr_core.interfaces import Registration, Retrieval
from lcr_core.slam.keyframe_map import KeyframeMap, edge_information
from lcr_core.slam.loop_closing import ReferenceScores, degenerate, relative_rule
from lcr_core.slam.observability import AlignmentProfile, voxel_points, weak_axis_information
from lcr_core.slam.settings import RelocalizationSettings
from lcr_core.types import Keyframe, RegistrationResult


@dataclass
class RelocalizationRecord:
    keyframe: int
    scan: int
    target_keyframe: int
    target_scan: int
    method: str  # recent | retrieval
    distance: float
    score: float
    accepted: bool
    seconds: float
    transform: np.ndarray | None = None  # keyframe's LiDAR frame -> target's
    min_eigenvalue: float = float("nan")
    # why it was rejected: score | degenerate | unstable | unconfirmed | inconsistent; "observable":
    # accepted although degenerate; "relative": accepted by the relative score (rho_r not reached)
    reason: str = ""
    extra: dict = field(default_factory=dict)


class Relocalizer:
    def __init__(self, settings: RelocalizationSettings, registration: Registration,
                 retrieval: Retrieval | None, kmap: KeyframeMap) -> None:
        self.settings, self.registration, self.retrieval, self.kmap = settings, registration, retrieval, kmap
        self.last_time = -float("inf")
        # Set by the system when no loop closer fills this retrieval's database: then every keyframe
        # comes here and is added after its own relocalization.
        self.owns_index = False
        self.reference = ReferenceScores(registration, kmap)

    def state_dict(self) -> dict:
        return {"last_time": self.last_time, "reference": self.reference.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.last_time = float(state["last_time"])
        self.reference.load_state_dict(state["reference"])

    def discrepancy(self, kf: Keyframe, target: Keyframe, transform: np.ndarray) -> float:
        """Sigmas between where the registration and the graph put the keyframe, in the standard deviation
        the odometry edges between the two add up to (as loop closing's consistency test)."""
        with self.kmap.lock:
            e = (self.kmap.pose(target.id) @ transform)[:3, 3] - self.kmap.pose(kf.id)[:3, 3]
            sigma, _ = self.kmap.chain(target.id, kf.id)
        if not np.isfinite(sigma).all():
            return 0.0
        cov = sigma @ sigma.T + self.settings.translation_sigma**2 * np.eye(3)
        return float(np.sqrt(e @ np.linalg.solve(cov, e)))

    def decide(self, kf: Keyframe, target: Keyframe, result: RegistrationResult,
               profile: AlignmentProfile | None = None) -> tuple[str, np.ndarray | None, dict]:
        """(reason, information, diagnostics): reason "", "relative" or "observable" accepts with that
        information; score | degenerate | inconsistent rejects."""
        s, extra = self.settings, {}
        reason = ""
        if result.score <= s.rho_r:
            if s.relative_score <= 0 or result.score < s.relative_floor:
                return "score", None, extra
            extra["reference_score"] = self.reference(kf)
            passes, extra["relative_score"] = relative_rule(result.score, extra["reference_score"],
                                                            s.relative_score, s.relative_floor)
            if not passes:
                return "score", None, extra
            reason = "relative"
        info = edge_information(s.rotation_sigma, s.translation_sigma)
        if degenerate(result, self.settings.max_degeneracy):
            axis = result.extras.get("weak_axis") if result.extras else None
            if s.observability_shift <= 0 or axis is None:
                return "degenerate", None, extra
            if profile is None:
                profile = AlignmentProfile(kf.scan, target.scan, np.asarray(axis), s.observability_voxel,
                                           s.observability_distance)
            held = profile.observability(np.asarray(result.transform), s.observability_shift)
            extra["observability"] = held
            if held < s.min_axial_points:
                return "degenerate", None, extra
            # Looser along the axis than across it: a few faces pin it, not the walls and floor.
            # (The axis in the keyframe's frame: a between-factor's noise lives in its second pose's frame.)
            source_axis = np.asarray(result.transform)[:3, :3].T @ profile.axis
            info, reason = weak_axis_information(s, source_axis, s.observable_sigma), "observable"
        if s.max_discrepancy_sigmas > 0:
            extra["discrepancy"] = self.discrepancy(kf, target, np.asarray(result.transform))
            if extra["discrepancy"] > s.max_discrepancy_sigmas:
                return "inconsistent", None, extra
        return reason, info, extra

    def _search_width(self, kf: Keyframe, target: Keyframe, axis: np.ndarray) -> float:
        """The odometry's own standard deviation along the axis between the two keyframes (a degenerated
        step's may be off by its own length), capped at axial_search."""
        with self.kmap.lock:
            _, weak = self.kmap.chain(target.id, kf.id)
            a = self.kmap.pose(target.id)[:3, :3] @ axis
        sigma = float(np.linalg.norm(weak @ a)) if np.isfinite(weak).all() else float("inf")
        return float(np.clip(sigma, 4 * self.settings.axial_step, self.settings.axial_search))

    def _search_weak_axis(self, kf: Keyframe, target: Keyframe, result: RegistrationResult, extra: dict,
                          profile: AlignmentProfile) -> RegistrationResult:
        """A local registration in a degenerate stretch stays where the odometry's guess put it, which
        has slipped along the weak axis. Search that axis for the offset where the most axis-facing
        surfaces line up (a fixture both scans see); when one offset stands out (at least
        min_axial_points, twice any other farther than 2 observability_shift), register again there.
        A global registration is only checked: far from the best offset, or with a second one nearly as
        good, it is marked unstable."""
        s = self.settings
        T = np.asarray(result.transform)
        width = self._search_width(kf, target, profile.axis)
        offset, best, other = profile.search(T, width, s.axial_step, 2.0 * max(s.observability_shift, s.axial_step))
        extra.update(axial_width=width, axial_offset=offset, axial_best=best, axial_other=other)
        if not getattr(self.registration, "needs_initial_guess", False):
            # A global registration (LCR-Net) cannot be restarted there, and has no odometry guess to break
            # a tie: one that is not at the one best fit along its own weak axis took an aliased optimum
            # (periodic facades through a portal, a tunnel's two ends flipped).
            away = abs(offset) > max(s.observability_shift, s.axial_step)
            extra["unstable"] = best >= s.min_axial_points and (away or other > best / 2)
            return result
        if best < s.min_axial_points or other > best / 2 or abs(offset) < s.axial_step / 2:
            return result
        moved = T.copy()
        moved[:3, 3] += offset * profile.axis
        refined = self.registration.register(kf.scan, target.scan, moved)
        # Two estimates of the offset, the search's and the registration's from there, must agree: a
        # registration that slides off the searched optimum did not find it to be one (aliased faces).
        slide = float((np.asarray(refined.transform)[:3, 3] - moved[:3, 3]) @ profile.axis)
        extra["axial_slide"] = slide
        if abs(slide) > max(s.observability_shift, s.axial_step):
            extra["unstable"] = True
        return refined

    def _confirmed(self, kf: Keyframe, target: Keyframe, profile: AlignmentProfile | None,
                   result: RegistrationResult, extra: dict) -> bool:
        """A moving car lines up with itself between two scans as well as a niche does, at the offset its
        own motion adds. So the surfaces that pin a degenerate pair must be static: seen again where
        they are by an older reference, the non-degenerated keyframe before the target (the two
        references' relative pose comes from the graph, where both are well placed). A car has moved
        on; a fixture is still there (at least confirm_share of the supporting surface)."""
        from scipy.spatial import cKDTree

        s = self.settings
        second = self.kmap.last_non_degenerate(target.id)
        if second is None or profile is None:
            return False
        support = profile.support(np.asarray(result.transform))
        with self.kmap.lock:
            T = se3.invert(self.kmap.pose(second.id)) @ self.kmap.pose(target.id)
        points = voxel_points(np.asarray(second.scan.points, dtype=np.float64), s.observability_voxel)
        if not len(support) or not len(points):
            return False
        d, _ = cKDTree(points).query(support @ T[:3, :3].T + T[:3, 3], distance_upper_bound=0.5)
        share = float(np.isfinite(d).mean())
        extra.update(confirm_keyframe=second.id, confirm_share=share)
        return share >= s.confirm_share

    def _try(self, kf: Keyframe, target: Keyframe, method: str, distance: float) -> RelocalizationRecord:
        start = time.perf_counter()
        initial = self.kmap.relative_estimate(kf, target) if method == "recent" else None
        result = self.registration.register(kf.scan, target.scan, initial)
        extra: dict = {}
        profile = None
        axis = result.extras.get("weak_axis") if result.extras else None
        s = self.settings
        if degenerate(result, s.max_degeneracy) and axis is not None and (s.axial_search > 0 or s.observability_shift > 0):
            profile = AlignmentProfile(kf.scan, target.scan, np.asarray(axis), s.observability_voxel,
                                       s.observability_distance)
            if s.axial_search > 0:
                result = self._search_weak_axis(kf, target, result, extra, profile)
        reason, info, diagnostics = self.decide(kf, target, result, profile)
        extra.update(diagnostics)
        if info is not None and extra.get("unstable"):
            reason, info = "unstable", None
        if reason == "observable" and self.settings.confirm_observable \
                and not self._confirmed(kf, target, profile, result, extra):
            reason, info = "unconfirmed", None
        accepted = info is not None
        if accepted:
            self.kmap.add_constraint(target.id, kf.id, result.transform, info)
            kf.degenerate = False
        return RelocalizationRecord(kf.id, kf.scan_index, target.id, target.scan_index, method, distance,
                                    float(result.score), accepted, time.perf_counter() - start,
                                    np.asarray(result.transform), float(result.min_eigenvalue), reason, extra)

    def __call__(self, kf: Keyframe) -> list[RelocalizationRecord]:
        records = self.relocalize(kf) if kf.degenerate else []
        if self.owns_index and self.retrieval is not None:
            self.retrieval.add(kf.id, self.kmap.describe(kf, self.retrieval))
        return records

    def relocalize(self, kf: Keyframe) -> list[RelocalizationRecord]:
        """1) the most recent non-degenerated keyframe; 2) else the most similar keyframe by descriptor."""
        if self.settings.rate_hz > 0 and kf.timestamp - self.last_time < 1.0 / self.settings.rate_hz:
            return []
        self.last_time = kf.timestamp
        records = []
        recent = self.kmap.last_non_degenerate(kf.id)
        if recent is not None:
            records.append(self._try(kf, recent, "recent", float("nan")))
            if records[-1].accepted:
                return records
        if self.retrieval is not None:
            descriptor = self.kmap.describe(kf, self.retrieval)
            for hit in self.retrieval.query(descriptor, k=5, exclude_recent=0):
                if hit.distance >= self.settings.rho_s:
                    break
                target = self.kmap.keyframes[hit.key]
                if hit.key == kf.id or target.degenerate or (recent is not None and hit.key == recent.id):
                    continue
                records.append(self._try(kf, target, "retrieval", float(hit.distance)))
                break
        return records
