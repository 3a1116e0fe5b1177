"""Tracking: clean each scan, run the odometry, decide keyframes (the paper's rules)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcr_core.slam.settings import KeyframeSettings, ScanFilter, TrackingSettings
from lcr_core.types import OdometryResult, Scan


@dataclass
class CleanedScan:
    scan: Scan | None  # None: skip it
    dropped: int = 0  # non-finite / corrupt points removed
    reason: str = ""  # why it was skipped or cleaned


def _repeated(pts: np.ndarray) -> np.ndarray:
    """Mask of exact repeats of an earlier point. Equal points have equal 1-D hashes: a plain sort
    of the hashes answers "none" for a clean scan (3 ms for 120k points, 6x less than np.unique
    with axis=0); only then are the candidates sorted and compared coordinate by coordinate."""
    mask = np.zeros(len(pts), dtype=bool)
    if len(pts) < 2:
        return mask
    bits = np.ascontiguousarray(pts, dtype=np.float32).view(np.uint32).astype(np.uint64)
    h = bits[:, 0] * np.uint64(73856093) ^ bits[:, 1] * np.uint64(19349663) ^ bits[:, 2] * np.uint64(83492791)
    sorted_h = np.sort(h)
    if not (sorted_h[1:] == sorted_h[:-1]).any():
        return mask
    order = np.argsort(h, kind="stable")
    same = (h[order[1:]] == h[order[:-1]]) & (pts[order[1:]] == pts[order[:-1]]).all(axis=1)
    mask[order[1:][same]] = True
    return mask


def clean_points(scan: Scan, rules: ScanFilter) -> CleanedScan:
    """Drop non-finite, far-out and duplicated points; skip scans with too few points. Nothing that
    can abort a library (kiss-icp aborts on some inputs) passes through. A pure function of the
    scan: the tracking loop runs it ahead, on another thread."""
    pts = scan.points if scan.points.dtype.kind == "f" else scan.points.astype(np.float64)
    # One squared range per point answers all three tests: it is non-finite when any coordinate
    # is (or overflows), and per-row all() reductions would cost 5x more on a 120k-point scan.
    with np.errstate(over="ignore", invalid="ignore"):
        r2 = np.einsum("ij,ij->i", pts, pts)
        corrupt = ~np.isfinite(r2) | (r2 >= rules.max_coordinate**2)
        ok = (r2 < rules.max_range**2) & (r2 > 0.05**2) & ~corrupt  # out of range: normal, no warning
    invalid = int(corrupt.sum())
    keep = np.flatnonzero(ok)
    repeated = _repeated(pts[keep] if len(keep) < len(pts) else pts)
    duplicates = int(repeated.sum())
    if duplicates:
        keep = keep[~repeated]
    if len(keep) < len(pts):
        pts = np.take(pts, keep, axis=0)
    dropped = invalid + duplicates
    if len(pts) < rules.min_points:
        return CleanedScan(None, dropped, f"{len(pts)} valid points (< {rules.min_points})")
    # A few exact duplicates are normal; many, or any non-finite point, mean a broken driver or file.
    noteworthy = invalid > 0 or duplicates > 0.01 * max(len(keep), 1)
    reason = f"dropped {invalid} non-finite or corrupt and {duplicates} duplicated points" if noteworthy else ""
    intensity = scan.intensity[keep] if scan.intensity is not None and len(keep) < len(scan.points) else scan.intensity
    return CleanedScan(Scan(pts, intensity, scan.timestamp, scan.index), dropped, reason)


def fix_timestamp(cleaned: CleanedScan, last_timestamp: float | None) -> CleanedScan:
    """Duplicated or decreasing stamps: keep the scan, give it a stamp just after the last one."""
    if cleaned.scan is None:
        return cleaned
    scan, stamp = cleaned.scan, float(cleaned.scan.timestamp)
    if np.isfinite(stamp) and (last_timestamp is None or stamp > last_timestamp):
        return cleaned
    new = (last_timestamp or 0.0) + 1e-3
    reason = (cleaned.reason + "; " if cleaned.reason else "") + f"timestamp {scan.timestamp!r} not increasing"
    return CleanedScan(Scan(scan.points, scan.intensity, new, scan.index), cleaned.dropped, reason)


def clean_scan(scan: Scan, rules: ScanFilter, last_timestamp: float | None) -> CleanedScan:
    """clean_points, then fix_timestamp."""
    return fix_timestamp(clean_points(scan, rules), last_timestamp)


class KeyframeSelector:
    """A keyframe every `distance` metres or `max_scans` scans, plus the paper's three rules for
    degenerated scans: the first degenerated scan after non-degenerated ones; the first
    non-degenerated scan after a degenerated one that was not a keyframe; every `degenerate_interval`
    seconds inside a degenerated run."""

    def __init__(self, rules: KeyframeSettings) -> None:
        self.rules = rules
        self.last_pose: np.ndarray | None = None
        self.last_time = 0.0
        self.scans_since = 0
        self.prev_degenerate = False
        self.prev_was_keyframe = True

    def __call__(self, pose: np.ndarray, degenerate: bool, timestamp: float) -> bool:
        self.scans_since += 1
        if self.last_pose is None:
            is_kf = True
        elif degenerate and not self.prev_degenerate:
            is_kf = True
        elif not degenerate and self.prev_degenerate and not self.prev_was_keyframe:
            is_kf = True
        elif degenerate and timestamp - self.last_time >= self.rules.degenerate_interval:
            is_kf = True
        else:
            moved = np.linalg.norm(pose[:3, 3] - self.last_pose[:3, 3])
            is_kf = moved >= self.rules.distance or self.scans_since >= self.rules.max_scans
        if is_kf:
            self.last_pose, self.last_time, self.scans_since = pose, timestamp, 0
        self.prev_degenerate, self.prev_was_keyframe = degenerate, is_kf
        return is_kf


def odometry_information(settings: TrackingSettings, relative: np.ndarray, odom: OdometryResult,
                         prev_pose: np.ndarray) -> np.ndarray:
    """6x6 information (GTSAM order: rotation, translation) of the edge between two keyframes.

    Degenerated steps get a large translational sigma along the weak axis (in the previous
    keyframe's frame), in proportion to the step: with a uniform covariance the graph would spread a
    tunnel's slip over the lap.
    """
    if settings.use_odometry_information and odom.information is not None:
        return np.asarray(odom.information, dtype=float)
    cov = np.diag([settings.rotation_sigma**2] * 3 + [settings.translation_sigma**2] * 3)
    if odom.degenerate:
        axis = odom.weak_axis if odom.weak_axis is not None else np.array([1.0, 0.0, 0.0])
        axis = prev_pose[:3, :3].T @ (np.asarray(axis, float) / (np.linalg.norm(axis) + 1e-12))
        sigma = max(settings.degenerate_sigma_min, settings.degenerate_sigma_per_metre * float(np.linalg.norm(relative[:3, 3])))
        cov[3:, 3:] += sigma**2 * np.outer(axis, axis)
    return np.linalg.inv(cov)
