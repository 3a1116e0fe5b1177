import numpy as np

from lcr_core import se3
from lcr_core.slam.settings import KeyframeSettings, ScanFilter, TrackingSettings
from lcr_core.slam.tracking import KeyframeSelector, clean_scan, odometry_information
from lcr_core.types import OdometryResult, Scan


def _pose(x):
    return se3.make(translation=(x, 0, 0))


def test_keyframes_by_distance_and_scan_count():
    sel = KeyframeSelector(KeyframeSettings(distance=2.0, max_scans=5, degenerate_interval=1.0))
    flags = [sel(_pose(0.5 * i), False, 0.1 * i) for i in range(10)]
    assert flags == [True, False, False, False, True, False, False, False, True, False]
    # Standing still: a keyframe every max_scans scans anyway.
    sel = KeyframeSelector(KeyframeSettings(distance=2.0, max_scans=3, degenerate_interval=1.0))
    assert [sel(_pose(0.0), False, 0.1 * i) for i in range(7)] == [True, False, False, True, False, False, True]


def test_the_papers_three_degenerate_rules():
    sel = KeyframeSelector(KeyframeSettings(distance=100.0, max_scans=1000, degenerate_interval=1.0))
    degenerate = [False, False] + [True] * 12 + [False, False]
    flags = [sel(_pose(0.1 * i), d, 0.1 * i) for i, d in enumerate(degenerate)]
    assert flags[0]                      # first scan
    assert not flags[1]
    assert flags[2]                      # rule 1: first degenerated scan after non-degenerated ones
    assert flags[3:12] == [False] * 9 and flags[12]  # rule 3: every 1 s inside the degenerated run
    assert not flags[13]
    assert flags[14]                     # rule 2: first non-degenerated after a non-keyframe degenerated one
    assert not flags[15]


def test_rule_two_does_not_fire_when_the_last_degenerated_scan_was_a_keyframe():
    sel = KeyframeSelector(KeyframeSettings(distance=100.0, max_scans=1000, degenerate_interval=1.0))
    flags = [sel(_pose(0.0), d, 0.1 * i) for i, d in enumerate([False, True, False])]
    assert flags == [True, True, False]


def test_clean_scan_drops_bad_points_and_skips_tiny_scans():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-20, 20, (500, 3)).astype(np.float32)
    pts[:10] = np.nan
    pts[10:20] = np.inf
    pts[20:25] = 1e7
    pts[30:40] = pts[40:50]  # duplicates
    out = clean_scan(Scan(pts, timestamp=1.0), ScanFilter(min_points=100), last_timestamp=0.5)
    assert out.scan is not None and out.dropped == 35 and len(out.scan) == 465
    assert np.isfinite(out.scan.points).all()
    tiny = clean_scan(Scan(pts[:5]), ScanFilter(min_points=100), None)
    assert tiny.scan is None and "valid points" in tiny.reason
    empty = clean_scan(Scan(np.zeros((0, 3))), ScanFilter(), None)
    assert empty.scan is None


def test_clean_scan_repairs_non_increasing_timestamps():
    pts = np.random.default_rng(1).uniform(-20, 20, (300, 3))
    out = clean_scan(Scan(pts, timestamp=1.0), ScanFilter(), last_timestamp=2.0)
    assert out.scan.timestamp > 2.0 and "timestamp" in out.reason


def test_degenerate_edges_are_loose_along_the_weak_axis_only():
    settings = TrackingSettings()
    prev = se3.make(se3.rot_z(np.pi / 2))  # weak axis world x = previous keyframe's -y
    odom = OdometryResult(pose=np.eye(4), degenerate=True, weak_axis=np.array([1.0, 0, 0]))
    step = se3.make(translation=(0, 5.0, 0))  # 5 m along the weak axis
    cov = np.linalg.inv(odometry_information(settings, step, odom, prev))[3:, 3:]
    assert cov[1, 1] > 0.9 * 5.0**2 and cov[0, 0] < 0.01 and cov[2, 2] < 0.01  # sigma ~ the step
    short = np.linalg.inv(odometry_information(settings, np.eye(4), odom, prev))[3:, 3:]
    assert np.isclose(short[1, 1], settings.degenerate_sigma_min**2 + settings.translation_sigma**2)  # the floor
    normal = odometry_information(settings, np.eye(4), OdometryResult(pose=np.eye(4)), prev)
    assert np.allclose(np.linalg.inv(normal)[3:, 3:], np.eye(3) * settings.translation_sigma**2)


def test_clean_points_is_pure_and_fix_timestamp_does_the_ordering():
    from lcr_core.slam.tracking import clean_points, fix_timestamp

    pts = np.random.default_rng(3).normal(size=(500, 3)) * 10
    pts[7] = np.inf
    pts[8] = pts[9]
    cleaned = clean_points(Scan(pts, timestamp=1.0, index=4), ScanFilter())
    assert len(cleaned.scan.points) == 498 and cleaned.dropped == 2 and cleaned.scan.timestamp == 1.0
    later = fix_timestamp(cleaned, last_timestamp=0.5)
    assert later.scan.timestamp == 1.0 and later.reason == cleaned.reason
    stale = fix_timestamp(cleaned, last_timestamp=3.0)
    assert stale.scan.timestamp > 3.0 and "not increasing" in stale.reason
    assert fix_timestamp(clean_points(Scan(pts[:3]), ScanFilter()), 0.0).scan is None
