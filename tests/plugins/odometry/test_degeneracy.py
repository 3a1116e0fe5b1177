"""Degeneracy (Zhang et al. 2016, the measure of SLAM_NOTES.md): tunnels flagged, streets not."""

from __future__ import annotations

import numpy as np
import pytest

from lcr_core.registry import load_registry
from plugins.odometry.degeneracy import (
    Degeneracy,
    assess,
    information_matrix,
    jacobian_rows,
    translational_eigen,
)
from tests.plugins.odometry.scenes import furnished_street, portal_tunnel, tunnel
from tests.synthetic import pose_xy_yaw, scan_at

BUILTINS = ["kiss_icp", "aloam", "floam"]


def _build(name):
    return load_registry().build("odometry", {"name": name})


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_isotropic_normals_give_one_third_and_coplanar_normals_zero():
    rng = np.random.default_rng(0)
    n = _unit(rng.normal(size=(20000, 3)))
    lam, _ = translational_eigen(n)
    assert abs(lam - 1 / 3) < 0.01
    flat = n.copy()
    flat[:, 0] = 0.0  # every normal in the y-z plane: nothing observes x
    flat /= np.linalg.norm(flat, axis=1, keepdims=True)
    lam, axis = translational_eigen(flat)
    assert lam < 1e-9 and abs(axis[0]) > 0.999


def test_information_is_rotation_first_and_inflated_along_the_weak_axis():
    rng = np.random.default_rng(1)
    # Points on the y-z walls of a corridor along x, normals +-y and +-z.
    pts = rng.uniform(-10, 10, size=(400, 3))
    normals = np.zeros_like(pts)
    normals[:200, 1] = 1.0
    normals[200:, 2] = 1.0
    deg = assess(pts, normals, threshold=0.05)
    assert deg.degenerate and abs(deg.weak_axis_body[0]) > 0.999
    info = information_matrix(deg, sigma=0.05, weak_axis_sigma=2.0)
    cov = np.linalg.inv(info)
    assert np.sqrt(cov[3, 3]) > 2.0  # translation x (index 3: translation comes after rotation)
    assert np.sqrt(cov[4, 4]) < 0.2 and np.sqrt(cov[5, 5]) < 0.2
    assert np.allclose(info, info.T) and np.linalg.eigvalsh(info).min() > 0
    # Well constrained: the same scaling, no inflation.
    iso = assess(pts, _unit(rng.normal(size=(400, 3))), threshold=0.05)
    assert not iso.degenerate
    sigmas = np.sqrt(np.linalg.inv(information_matrix(iso, 0.05, 2.0))[3:, 3:].diagonal())
    assert sigmas.max() < 0.08  # about sigma = 0.05 on every axis
    forced = Degeneracy(iso.min_eigenvalue, iso.weak_axis_body, True, iso.jtj, iso.count)
    forced_cov = np.linalg.inv(information_matrix(forced, 0.05, 2.0))[3:, 3:]
    assert iso.weak_axis_body @ forced_cov @ iso.weak_axis_body > 4.0


def test_compiled_moments_equal_the_jacobian_products():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-30, 30, size=(700, 3))
    normals = _unit(rng.normal(size=(700, 3)) * [1.0, 0.2, 3.0])  # anisotropic: a distinct weak axis
    planes = rng.random(700) < 0.6  # edge rows enter J^T J but not the measure
    deg = assess(pts, normals, threshold=0.05, plane_rows=planes)
    J = jacobian_rows(pts, normals)
    assert np.allclose(deg.jtj, J.T @ J / len(J), rtol=1e-12, atol=1e-12)
    lam, axis = translational_eigen(normals[planes])
    assert deg.count == planes.sum() and np.isclose(deg.min_eigenvalue, lam, rtol=1e-12)
    assert np.allclose(deg.weak_axis_body, axis, atol=1e-9)


def test_too_few_rows_are_degenerate():
    deg = assess(np.zeros((5, 3)), np.tile([0.0, 0.0, 1.0], (5, 1)), threshold=0.05)
    assert deg.degenerate and deg.min_eigenvalue == 0.0


@pytest.fixture(scope="module")
def tunnel_scans():
    scene = tunnel()
    return [scan_at(scene, pose_xy_yaw(0.5 * i, 0.0, 0.0), beams=32, azimuths=900, noise=0.02, seed=i)
            for i in range(6)]


@pytest.fixture(scope="module")
def street_scans():
    scene = furnished_street(seed=2)
    return [scan_at(scene, pose_xy_yaw(1.0 * i, 0.0, 0.01 * i), beams=32, azimuths=900, noise=0.02, seed=i)
            for i in range(8)]


@pytest.mark.parametrize("name", BUILTINS)
def test_tunnel_is_degenerate_along_its_axis(name, tunnel_scans):
    odom = _build(name)
    results = [odom.register_frame(s) for s in tunnel_scans]
    for r in results[1:]:
        assert r.degenerate and r.min_eigenvalue < 0.05, (name, r.min_eigenvalue)
        assert abs(_unit(r.weak_axis)[0]) > 0.95, (name, r.weak_axis)
        cov = np.linalg.inv(r.information)
        # The odometry edge says so: metres of freedom along the tunnel, centimetres across it.
        assert np.sqrt(cov[3, 3]) > 1.0 and np.sqrt(cov[4, 4]) < 0.3, (name, np.sqrt(np.diag(cov)))


@pytest.mark.parametrize("name", BUILTINS)
def test_street_is_not_degenerate(name, street_scans):
    odom = _build(name)
    results = [odom.register_frame(s) for s in street_scans]
    # kiss-icp's first, unpredicted step from a standstill is its transient (the measure is honest
    # about a poor alignment there); from then on every scan must be well constrained.
    for r in results[2:]:
        assert not r.degenerate and r.min_eigenvalue > 0.07, (name, r.min_eigenvalue)


@pytest.mark.parametrize("name", ["aloam", "floam"])
def test_tunnel_keeps_the_last_well_constrained_velocity(name):
    """Drive at 1 m per scan out of a cluttered yard into a featureless tunnel: inside, every scan is
    flagged and the pose keeps pace with the car (its speed from before the tunnel) instead of
    stalling as kiss-icp does from a standstill. The remapping itself is tested in test_loam.py: in
    this ideal tunnel a free solve has no gradient along x either."""
    scene = portal_tunnel(portal_x=15.0)
    speeds = np.minimum(0.3 * np.arange(1, 36), 1.0)
    x = np.r_[0.0, np.cumsum(speeds)]
    odom = _build(name)
    results = [odom.register_frame(scan_at(scene, pose_xy_yaw(xi, 0.0, 0.0), beams=32, azimuths=900,
                                           noise=0.02, seed=i)) for i, xi in enumerate(x)]
    deep = [r for r, xi in zip(results, x) if xi > 30.0]
    assert deep and all(r.degenerate for r in deep)
    assert abs(results[-1].pose[0, 3] - x[-1]) < 1.0, (results[-1].pose[0, 3], x[-1])


@pytest.mark.parametrize("constrain", [True, False])
def test_kiss_icp_keeps_the_last_well_constrained_speed_along_the_weak_axis(constrain):
    """kiss-icp's own solve cannot be steered, so the wrapper corrects its result: with
    constrain_weak_axis a degenerated scan's step along the weak axis becomes the last well-constrained
    one's, and kiss-icp continues from there; across the axis, and without the option, kiss-icp's
    step stands. (From a standstill in a synthetic tunnel kiss-icp never reaches a well-constrained
    speed, so this is tested on the step itself.)"""
    from plugins.odometry.degeneracy import Degeneracy

    odom = load_registry().build("odometry", {"name": "kiss_icp", "constrain_weak_axis": constrain})
    good = Degeneracy(0.2, np.array([1.0, 0.0, 0.0]), False, np.eye(6), 500)
    prev, moved = pose_xy_yaw(10.0, 0.0), pose_xy_yaw(11.0, 0.0)
    assert odom._keep_speed(prev, moved, good) is moved and odom.good_velocity[0, 3] == pytest.approx(1.0)
    stalled = pose_xy_yaw(12.0, 0.05)  # 0.1 m along x (the weak axis) after 11.9, and 0.05 m across
    tunnel = Degeneracy(0.01, np.array([1.0, 0.0, 0.0]), True, np.eye(6), 500)
    pose = odom._keep_speed(pose_xy_yaw(11.9, 0.0), stalled, tunnel)
    if constrain:
        assert pose[0, 3] == pytest.approx(12.9) and pose[1, 3] == pytest.approx(0.05)
        assert np.allclose(odom.kiss.last_pose, pose)
    else:
        assert pose is stalled
    assert odom.good_velocity[0, 3] == pytest.approx(1.0)  # a degenerated step is never the reference


def test_compiled_normals_equal_the_numpy_pca():
    """pca_kernel (what normals_from_cloud runs) against the vectorised reference, pca_normals."""
    from scipy.spatial import cKDTree

    from plugins.odometry.degeneracy import pca_normals
    from plugins.odometry.pca_kernel import pca_normals_at

    rng = np.random.default_rng(4)
    cloud = rng.normal(size=(600, 3)) * [8.0, 8.0, 0.2]  # a noisy ground plane ...
    cloud[:200, 0] = rng.normal(size=200) * 0.01  # ... a wall ...
    cloud[200:260] = np.outer(rng.uniform(-5, 5, 60), [0.3, 0.9, 0.1])  # ... and a line (not planar)
    _, idx = cKDTree(cloud).query(cloud[::3], k=7)
    expected, expected_ok = pca_normals(cloud[idx], planarity=0.2)
    normals, ok = pca_normals_at(cloud, idx, 0.2, 0.05)
    np.testing.assert_allclose(normals, expected, atol=1e-9)
    np.testing.assert_array_equal(ok, expected_ok)
    assert 0.3 < ok.mean() < 1.0  # both planar and non-planar neighbourhoods were tested


@pytest.mark.parametrize("spread", [1.0, 5000.0])  # a kiss-icp cloud; one in a box too big for fine cells
def test_compiled_neighbours_equal_the_kd_tree(spread):
    from scipy.spatial import cKDTree

    from lcr_core.nn.grid_knn import knn_within

    rng = np.random.default_rng(5)
    cloud = np.concatenate([rng.uniform(-10, 10, (900, 3)) * [1.0, 1.0, 0.1],
                            rng.uniform(-10, 10, (20, 3)) * spread])
    queries = np.concatenate([cloud[::3], rng.uniform(-12, 12, (30, 3))])  # some off the cloud
    dist, expected = cKDTree(cloud).query(queries, k=7, distance_upper_bound=1.2)
    idx, full = knn_within(cloud, queries, 7, 1.2)
    np.testing.assert_array_equal(full, np.isfinite(dist[:, -1]))
    np.testing.assert_array_equal(idx[full], expected[full])
    assert 0.2 < full.mean() < 0.9


@pytest.mark.parametrize("case", ["street", "tunnel", "few", "empty"])
def test_fused_plane_degeneracy_equals_normals_then_assess(case, street_scans, tunnel_scans):
    """kiss_icp's one-pass measure gives assess(normals_from_cloud(...)) bit for bit."""
    from plugins.odometry.degeneracy import normals_from_cloud, plane_degeneracy

    rng = np.random.default_rng(6)
    cloud = {"street": lambda: street_scans[3].points[::40], "tunnel": lambda: tunnel_scans[2].points[::40],
             "few": lambda: rng.uniform(-5, 5, (40, 3)) * [1.0, 1.0, 0.01], "empty": lambda: np.zeros((0, 3))}[case]()
    cloud = np.asarray(cloud, dtype=np.float64)
    queries = cloud[::2]
    normals, ok = normals_from_cloud(cloud, queries, k=7, radius=3.0, planarity=0.2)
    expected = assess(queries[ok], normals[ok], 0.05)
    got = plane_degeneracy(cloud, queries, 0.05, k=7, radius=3.0, planarity=0.2)
    assert got.count == expected.count and got.degenerate == expected.degenerate
    assert got.min_eigenvalue == expected.min_eigenvalue
    np.testing.assert_array_equal(got.jtj, expected.jtj)
    np.testing.assert_array_equal(got.weak_axis_body, expected.weak_axis_body)
    if case in ("street", "tunnel"):
        assert 30 <= got.count < len(queries)  # planar and non-planar neighbourhoods both met
