"""The kiss_icp plugin is kiss-icp itself (same poses with plane_refine off), with its settings passed through."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from lcr_core.errors import ConfigError
from plugins.odometry.kiss_icp import KissICPOdometry
from tests.plugins.odometry.scenes import furnished_street
from tests.synthetic import pose_xy_yaw, scan_at


@pytest.fixture(scope="module")
def scans():
    scene = furnished_street(seed=0)
    return [scan_at(scene, pose_xy_yaw(0.8 * i, 0.0, 0.01 * i), beams=32, azimuths=900, noise=0.02, seed=i)
            for i in range(6)]


def test_poses_are_kiss_icps_own(scans):
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    config = KISSConfig()
    config.data.deskew = False
    config.mapping.voxel_size = 1.0
    direct = KissICP(config)
    plugin = KissICPOdometry(plane_refine="off")
    for s in scans:
        direct.register_frame(s.points.astype(np.float64), np.zeros(0))
        # Same algorithm, same input: equal up to the rounding of kiss-icp's threaded reductions.
        np.testing.assert_allclose(plugin.register_frame(s).pose, direct.last_pose, atol=1e-6)


def test_settings_pass_through_and_win():
    odom = KissICPOdometry(max_range=80.0, settings={
        "registration": {"max_num_iterations": 7},
        "adaptive_threshold": {"initial_threshold": 3.0},
        "data": {"min_range": 2.5},
    })
    c = odom.config
    assert c.registration.max_num_iterations == 7
    assert c.adaptive_threshold.initial_threshold == 3.0
    assert c.data.min_range == 2.5 and c.data.max_range == 80.0
    assert c.mapping.voxel_size == pytest.approx(0.8)  # kiss-icp's rule: max_range / 100
    assert KissICPOdometry(voxel_size=0.6).config.mapping.voxel_size == 0.6


@pytest.mark.parametrize("settings, word", [
    ({"mapping": {"voxel_sise": 1.0}}, "voxel_sise"),
    ({"maping": {"voxel_size": 1.0}}, "maping"),
    ({"data": 3}, "data"),
])
def test_bad_settings_name_the_key(settings, word):
    with pytest.raises(ConfigError, match=word):
        KissICPOdometry(settings=settings)


def test_deskew_never_hands_kiss_icp_timestamps_it_aborts_on():
    """kiss-icp aborts the whole process on constant timestamps when deskewing: run in a child."""
    code = textwrap.dedent("""
        import numpy as np
        from lcr_core.types import Scan
        from plugins.odometry.kiss_icp import KissICPOdometry
        odom = KissICPOdometry(deskew=True)
        rng = np.random.default_rng(0)
        ray = np.array([1.0, 0.0, 0.2])  # every point at one azimuth: all derived times equal
        for i in range(3):
            odom.register_frame(Scan(points=(ray * rng.uniform(2, 40, (400, 1))).astype(np.float32)))
        for i in range(3):
            odom.register_frame(Scan(points=rng.normal(0, 10, (3000, 3)).astype(np.float32)))
        print("alive")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "alive" in out.stdout, out.stderr[-2000:]
