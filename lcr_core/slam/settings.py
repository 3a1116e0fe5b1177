"""Typed settings of the SLAM system (the non-component sections of a SLAM config)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class KeyframeSettings:
    distance: float = 1.0  # metres travelled since the last keyframe
    max_scans: int = 10  # also one every few scans: distance alone stops when the odometry stalls
    degenerate_interval: float = 1.0  # seconds between keyframes inside a degenerated run


@dataclass
class ScanFilter:
    min_points: int = 100
    max_coordinate: float = 1000.0  # metres from the sensor; farther points are dropped as corrupt
    max_range: float = 120.0


@dataclass
class TrackingSettings:
    keyframe: KeyframeSettings = field(default_factory=KeyframeSettings)
    scan_filter: ScanFilter = field(default_factory=ScanFilter)
    use_odometry_information: bool = False  # True: odometry edges carry the odometry's J^T J
    # rad per keyframe step. Yaw stays observed where translation is not (tunnel walls), and a loose
    # value lets a loop bend a slipped tunnel instead of shortening it (sim-tunnel-02: APE 29 m at
    # 0.01, 3.5 m at 0.001).
    rotation_sigma: float = 0.001
    translation_sigma: float = 0.05  # m
    # Along the weak axis of a degenerated step, sigma = max(degenerate_sigma_min, this x step length):
    # unobserved, the distance travelled may be off by its own size (a car braking in a tunnel while
    # the odometry keeps its speed), but not by more, or a loop could fold a tunnel to nothing.
    degenerate_sigma_per_metre: float = 1.0
    degenerate_sigma_min: float = 1.0  # m; also covers odometry that stalls (steps near zero)


@dataclass
class RelocalizationSettings:
    enabled: bool = True
    rho_r: float = 0.5  # accept a registration whose reliability score exceeds this
    rho_s: float = 0.3  # descriptor distance below which a retrieved keyframe is tried
    rate_hz: float = 2.5  # in sequence time; 0: every degenerated keyframe
    max_degeneracy: float = 0.0  # reject if the aligned pair's lambda_min is below (0: off)
    rotation_sigma: float = 0.01
    translation_sigma: float = 0.1
    # A degenerate pair (lambda_min below max_degeneracy) may still hold along its weak axis: a niche or
    # a cabinet among a tunnel's walls is a few percent of the normals, so lambda_min stays low. With
    # observability_shift > 0 such a pair is accepted when at least min_axial_points of its points lie
    # on target surfaces facing the weak axis (|n . a| > 0.3; on an observability_voxel grid, residual
    # below observability_distance) and leave them when the alignment slides observability_shift along
    # the axis, either way; its edge then has sigma observable_sigma along that axis, not the tight
    # translation_sigma. 0: the paper's rule.
    observability_shift: float = 0.0  # m
    observable_sigma: float = 0.5  # m
    min_axial_points: int = 30  # ~2.7 m^2 of axis-facing surface at 0.3 m voxels
    observability_distance: float = 0.3  # m
    observability_voxel: float = 0.3  # m
    # > 0 (m): when the pair is degenerate, slide the alignment along its weak axis, in axial_step steps,
    # as far as the odometry's own sigma along it (capped at this); where the most axis-facing surfaces
    # line up, if that offset stands out, a local registration (ICP) is run again from there; a global
    # one (LCR-Net) farther from it than observability_shift, or with a second offset half as good, is
    # rejected (unstable).
    axial_search: float = 0.0
    axial_step: float = 0.5
    # True: the surfaces that pin an accepted degenerate pair must be static, at least confirm_share of
    # them seen again (within 0.5 m) by the non-degenerated keyframe before the target: moving cars line
    # up with themselves too.
    confirm_observable: bool = False
    confirm_share: float = 0.5
    # Consistency with the odometry as in loop closing (0: off): beyond this many sigmas of the odometry
    # chain between the two keyframes, the registration is rejected (aliased fixtures, portals).
    max_discrepancy_sigmas: float = 0.0
    # Relative score as in loop closing (0: off, rho_r alone): a registration at or below rho_r is
    # still accepted when its score reaches this share of the keyframe's score against its previous
    # keyframe, and at least relative_floor.
    relative_score: float = 0.0
    relative_floor: float = 0.2
    registration: Any = None  # a registration node; None: the top-level `registration`
    retrieval: Any = None  # a retrieval node; None: the top-level `retrieval`


@dataclass
class LoopClosingSettings:
    enabled: bool = True
    rho_s: float = 0.4  # loose: verification decides
    exclude_recent: int = 100
    top_k: int = 1
    rate_hz: float = 1.0  # in sequence time; 0: every keyframe
    # False: only the keyframes loop closing processes (at rate_hz) are described and enter the
    # database, as the paper's 1 Hz thread does; a network's descriptor costs ~0.2 s on this CPU.
    # exclude_recent then counts those keyframes.
    describe_every_keyframe: bool = True
    min_score: float = 0.3  # registration reliability needed to accept
    max_degeneracy: float = 0.05  # reject loops whose aligned pair has lambda_min below this
    initial_guess: str = "none"  # none | estimate (the current pose-graph estimate)
    rotation_sigma: float = 0.02
    translation_sigma: float = 0.1
    # Consistency with the odometry (0: off): where the loop puts the query keyframe is compared with
    # the graph's estimate, in the standard deviation the odometry edges between the two add up to
    # (summed as systematic errors: tracking.translation_sigma per keyframe is the drift allowance,
    # a degenerated step's weak-axis sigma its possible bias); beyond this many sigmas the loop is
    # rejected. Perceptual aliasing (two town blocks alike) passes score and degeneracy tests.
    max_discrepancy_sigmas: float = 4.0
    # Relative score (0: off, the paper's absolute min_score alone): a candidate below min_score is
    # still accepted when its score reaches this share of the reference, what the query keyframe scores
    # against its previous keyframe with the same registration (what this sensor scores at this place),
    # and at least relative_floor. min_score set on one sensor does not carry to another.
    relative_score: float = 0.0
    relative_floor: float = 0.2
    # Pairwise consistency (0: off). With it on, a loop accepted by the relative rule alone waits for a
    # partner: another loop (accepted or waiting) whose query is at most pairwise_window keyframes away
    # and with which the odometry chains between their ends agree within this many sigmas (as in PCM);
    # both then enter the graph. A lone low-scoring loop stays out ("unconfirmed").
    pairwise_sigmas: float = 0.0
    pairwise_window: int = 30


@dataclass
class SystemSettings:
    mode: str = "sync"  # sync (deterministic) | threaded
    max_frames: int = 0  # 0: the whole sequence
    checkpoint_every: int = 200  # scans between saved states (for resume=true)
    progress: bool = True
    # Ground truth is read only for evaluation after the run (APE, loop labels), never by the estimator.
    false_loop_translation: float = 2.0
    false_loop_rotation_deg: float = 5.0
    # Keyframe scans kept in memory ("128MB", "1.5GB", "512MiB"; null: all); the rest wait on disk (store.py).
    memory_budget: Any = "128MB"
    # Blocks of this size or more get their own pages, given back when freed (null: the C library's
    # default, which lets a long LCR-Net run keep ~150 kB per keyframe of freed tensors; store.py)
    mmap_threshold: Any = "1MiB"


SECTIONS = {
    "tracking": TrackingSettings,
    "relocalization": RelocalizationSettings,
    "loop_closing": LoopClosingSettings,
    "system": SystemSettings,
}
