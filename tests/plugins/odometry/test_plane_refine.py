"""kiss_icp's point-to-plane refinement: the solve itself on crafted planes, and the drift it removes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lcr_core.errors import ConfigError
from plugins.odometry.kiss_icp import KissICPOdometry
from plugins.odometry.plane_refine import refine_to_map
from tests.plugins.odometry.scenes import furnished_street
from tests.synthetic import pose_xy_yaw, scan_at


def _planes(rng) -> np.ndarray:
    """A ground, two walls and a cross wall, densely sampled (world frame)."""
    ground = np.c_[rng.uniform(-30, 30, (6000, 2)), np.zeros(6000)]
    left = np.c_[rng.uniform(-30, 30, 2000), np.full(2000, 8.0), rng.uniform(0, 6, 2000)]
    right = np.c_[rng.uniform(-30, 30, 2000), np.full(2000, -8.0), rng.uniform(0, 6, 2000)]
    cross = np.c_[np.full(1500, 25.0), rng.uniform(-8, 8, 1500), rng.uniform(0, 6, 1500)]
    return np.vstack([ground, left, right, cross])


def _pose(rotvec_deg, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    T[:3, 3] = t
    return T


def test_full_refinement_recovers_a_small_pose_error():
    rng = np.random.default_rng(0)
    world = _planes(rng)
    truth = _pose([0.0, 0.0, 10.0], [2.0, 1.0, 1.7])
    scan = (world[::7] - truth[:3, 3]) @ truth[:3, :3]  # the same surfaces, sampled elsewhere, scan frame
    wrong = _pose([0.4, -0.5, 10.6], [2.15, 0.9, 1.78])
    fixed = refine_to_map(wrong, scan, world, "full", radius=1.0)
    err = np.linalg.inv(truth) @ fixed
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(err[:3, :3]).as_rotvec())) < 0.02
    assert np.linalg.norm(err[:3, 3]) < 0.005


def test_rpz_refinement_moves_only_roll_pitch_and_height():
    rng = np.random.default_rng(1)
    world = _planes(rng)
    truth = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 1.7])
    scan = (world[::7] - truth[:3, 3]) @ truth[:3, :3]
    wrong = _pose([0.3, -0.4, 0.0], [0.0, 0.0, 1.75])
    fixed = refine_to_map(wrong, scan, world, "rpz", radius=1.0)
    roll, pitch = Rotation.from_matrix(fixed[:3, :3]).as_euler("xyz", degrees=True)[:2]
    assert abs(roll) < 0.02 and abs(pitch) < 0.02 and abs(fixed[2, 3] - 1.7) < 0.005
    # x, y and yaw are left as they were
    assert np.allclose(fixed[:2, 3], 0.0, atol=1e-3)
    assert abs(Rotation.from_matrix(fixed[:3, :3]).as_euler("zyx", degrees=True)[0]) < 0.01


def test_too_few_planes_leave_the_pose_alone():
    pose = _pose([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    line = np.c_[np.linspace(0, 10, 50), np.zeros(50), np.zeros(50)]  # a line: no plane fits
    np.testing.assert_array_equal(refine_to_map(pose, line, line, "full"), pose)


@pytest.fixture(scope="module")
def sparse_drive():
    """16 beams down a furnished street at 1 m a scan: kiss-icp's point-to-point alignment pitches
    and falls short here, as it does on the simulator's 16-beam towns."""
    scene = furnished_street(seed=0)
    return [scan_at(scene, pose_xy_yaw(1.0 * i, 0.0, 0.0), beams=16, azimuths=900, noise=0.02, seed=i, index=i)
            for i in range(40)]


def _end_error(poses):
    end = poses[-1]
    tilt = np.degrees(np.linalg.norm(Rotation.from_matrix(end[:3, :3]).as_rotvec()))
    return tilt, float(np.linalg.norm(end[:3, 3] - [39.0, 0.0, 0.0]))


def test_plane_refinement_removes_kiss_icps_ring_drift(sparse_drive):
    runs = {mode: [KissICPOdometry(plane_refine=mode)] for mode in ("off", "full")}
    for mode, (odo,) in runs.items():
        runs[mode] = _end_error([odo.register_frame(s).pose for s in sparse_drive])
    (tilt_off, dist_off), (tilt, dist) = runs["off"], runs["full"]
    assert tilt < 0.1 and dist < 0.05, runs
    assert tilt < tilt_off / 3 and dist < dist_off / 3, runs


def test_a_dense_sensors_steps_keep_their_length():
    """64 beams down the same street: kiss-icp's steps fall short (0.35 m over 39 m). A refinement
    whose robust kernel is narrow from its first iteration stays near kiss-icp's estimate (1.4 cm
    short here, 3.4 % of every step on sim-town-00); the narrowing kernel lands on the truth."""
    scene = furnished_street(seed=0)
    drive = [scan_at(scene, pose_xy_yaw(1.0 * i, 0.0, 0.0), beams=64, azimuths=1024, noise=0.02, seed=i, index=i)
             for i in range(40)]
    ends = {}
    for mode in ("off", "full"):
        odo = KissICPOdometry(plane_refine=mode)
        ends[mode] = [odo.register_frame(s).pose for s in drive][-1]
    short_off, short = 39.0 - ends["off"][0, 3], 39.0 - ends["full"][0, 3]
    assert abs(short) < 0.005 and abs(short) < abs(short_off) / 10, (short_off, short)
    assert np.linalg.norm(ends["full"][1:3, 3]) < 0.02


def test_bad_plane_refine_names_the_key():
    with pytest.raises(ConfigError, match="plane_refine"):
        KissICPOdometry(plane_refine="yaw")
    with pytest.raises(ConfigError, match="plane_refine_points"):
        KissICPOdometry(plane_refine_points=5)


def test_a_corridors_axis_is_left_where_it_was():
    """Ground and two walls, nothing across: the corridor's axis is unobserved, so the refinement
    fixes the tilt and the height but does not move the pose along the corridor."""
    rng = np.random.default_rng(2)
    world = _planes(rng)
    world = world[world[:, 0] < 24.0]  # drop the cross wall
    truth = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 1.7])
    scan = (world[::7] - truth[:3, 3]) @ truth[:3, :3] + rng.normal(0.0, 0.02, (len(world[::7]), 3))
    wrong = _pose([0.3, -0.4, 0.0], [0.25, 0.0, 1.75])
    fixed = refine_to_map(wrong, scan, world, "full", radius=1.0)
    assert abs(fixed[0, 3] - 0.25) < 0.01  # without the remapping, noise slides it 0.2 m
    roll, pitch = Rotation.from_matrix(fixed[:3, :3]).as_euler("xyz", degrees=True)[:2]
    assert abs(roll) < 0.02 and abs(pitch) < 0.02 and abs(fixed[2, 3] - 1.7) < 0.005
