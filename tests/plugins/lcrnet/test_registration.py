"""The `lcrnet_lgr` / `lcrnet_ransac` registration plugins (random tiny weights: plumbing, direction
of the transform, score and caching; accuracy on real data is test_kitti.py's job)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from lcr_core import config, se3
from lcr_core.errors import ConfigError, DataError
from lcr_core.geometry import solvers
from lcr_core.registry import load_registry
from lcr_core.types import RegistrationResult, Scan
from plugins import lcrnet_common as common
from plugins.registration.lcrnet import LCRNetLGR, LCRNetRANSAC


@pytest.fixture(scope="module")
def shifted(street_scans):
    """A scan and a copy of it moved by a known translation: features of a copy match exactly even
    with random weights (the network is translation equivariant), so the transform is known."""
    a = street_scans[0][1]
    shift = np.array([1.3, -0.7, 0.2], dtype=np.float32)
    return a, Scan(a.points + shift, index=99), se3.make(translation=shift.astype(float))


@pytest.mark.parametrize("name", ["lcrnet_lgr", "lcrnet_ransac"])
def test_recovers_a_translated_copy(name, tiny_checkpoint, shifted):
    source, target, truth = shifted
    reg = load_registry().build("registration", {"name": name, "checkpoint": tiny_checkpoint})
    result = reg.register(source, target)
    assert isinstance(result, RegistrationResult)
    T = result.transform
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert se3.translation_error(T, truth) < 0.05 and se3.rotation_error_deg(T, truth) < 0.5
    assert 0.0 < result.score <= 1.0 and result.score == pytest.approx(result.extras["confidence"])
    assert 0 < result.inliers <= result.correspondences
    assert 0.0 < result.min_eigenvalue <= 1 / 3 + 1e-9
    assert result.extras["fitness"] > 0.9 and result.extras["solver"] == name.split("_")[1]
    assert result.extras["information"].shape == (6, 6)


def test_score_is_the_mean_assignment_score_of_the_inliers(tiny_checkpoint, shifted):
    source, target, _ = shifted
    reg = LCRNetLGR(checkpoint=tiny_checkpoint, inlier_threshold=0.3)
    result = reg.register(source, target)
    with torch.no_grad():
        out = reg.model.match(reg.entry(source).features, reg.entry(target).features, solve=False)
    T, _, mask = solvers.lgr(out["corr_a"], out["corr_b"], out["corr_scores"], out["corr_patch"],
                             inlier_threshold=0.3, refine_iters=reg.refine_iters, return_inliers=True)
    assert result.inliers == int(mask.sum())
    assert result.score == pytest.approx(float(out["corr_scores"][mask].mean()), rel=1e-5)


def test_a_keyframe_is_encoded_once(tiny_checkpoint, street_scans):
    """Retrieval and registration of one model share the encoder output of a scan."""
    places, revisit = street_scans
    retrieval = load_registry().build("retrieval", {"name": "lcrnet", "checkpoint": tiny_checkpoint})
    lgr = LCRNetLGR(checkpoint=tiny_checkpoint)
    ransac = LCRNetRANSAC(checkpoint=tiny_checkpoint, iterations=2000)
    scans = [Scan(s.points.copy(), index=s.index) for s in [*places[:3], revisit]]  # fresh objects
    cache = common.feature_cache(lgr.model, 0)
    before = cache.encoded
    for s in scans:
        retrieval.describe(s)
    for s in scans[:3]:
        lgr.register(scans[3], s)
        ransac.register(scans[3], s)
    assert cache.encoded - before == len(scans)
    assert all(cache.get(lgr.model, s).features.dense is not None for s in scans)


def test_ransac_is_repeatable_and_pickles(tiny_checkpoint, shifted):
    source, target, _ = shifted
    a = LCRNetRANSAC(checkpoint=tiny_checkpoint, iterations=3000, seed=3)
    b = pickle.loads(pickle.dumps(a))
    np.testing.assert_allclose(a.register(source, target).transform, b.register(source, target).transform,
                               atol=1e-6)


def test_bad_settings(tiny_checkpoint):
    with pytest.raises(ConfigError, match="inlier_threshold"):
        LCRNetLGR(checkpoint=tiny_checkpoint, inlier_threshold=0.0)
    with pytest.raises(ConfigError, match="iterations"):
        LCRNetRANSAC(checkpoint=tiny_checkpoint, iterations=0)
    with pytest.raises(ConfigError, match="unknown key"):
        load_registry().build("registration", {"name": "lcrnet_lgr", "checkpoint": tiny_checkpoint,
                                               "iterations": 5})


def test_inlier_ratio_score(tiny_checkpoint, shifted):
    source, target, _ = shifted
    result = LCRNetLGR(checkpoint=tiny_checkpoint, score="inlier_ratio").register(source, target)
    assert result.score == pytest.approx(result.inliers / result.correspondences)
    with pytest.raises(ConfigError, match="score"):
        LCRNetLGR(checkpoint=tiny_checkpoint, score="overlap")
    with pytest.raises(ConfigError, match="refine must be one of point_to_point, point_to_plane .got 'icp'"):
        LCRNetLGR(checkpoint=tiny_checkpoint, refine="icp")
    with pytest.raises(ConfigError, match="patch_pairs >= 0"):
        LCRNetLGR(checkpoint=tiny_checkpoint, patch_pairs=-1)


def test_fitness_score_rates_the_alignment_not_the_matches(tiny_checkpoint, shifted):
    source, target, truth = shifted
    reg = LCRNetLGR(checkpoint=tiny_checkpoint, score="fitness")
    right = reg.register(source, target)
    assert right.score == pytest.approx(right.extras["aligned_score"])
    assert right.score > 0.7  # a shifted copy: every point overlaps; residuals are the voxel grids' offset
    reg.solve = _solving_to(truth @ se3.make(se3.rot_z(np.radians(30.0)), [4.0, 0.0, 0.0]))
    assert reg.register(source, target).score < 0.5 * right.score


def _solving_to(transform: np.ndarray):
    """A `solve` that returns a fixed pose, standing in for a network estimate of known error."""
    def solve(out, target):
        return torch.as_tensor(transform), torch.ones(len(out["corr_a"]), dtype=torch.bool)
    return solve


def test_icp_refine_polishes_a_close_estimate_and_stays_local(tiny_checkpoint, shifted):
    source, target, truth = shifted
    close = truth @ se3.make(se3.rot_z(np.radians(2.0)), [0.3, -0.2, 0.0])
    wrong = truth @ se3.make(se3.rot_z(np.radians(90.0)), [6.0, 0.0, 0.0])
    reg = LCRNetLGR(checkpoint=tiny_checkpoint, icp_refine=[1.0, 0.5])
    reg.solve = _solving_to(close)
    result = reg.register(source, target)
    assert result.extras["icp_refined"]
    assert se3.translation_error(result.transform, truth) < 0.03
    assert se3.rotation_error_deg(result.transform, truth) < 0.2
    assert "icp_refine" in result.extras["timings"]
    reg.solve = _solving_to(wrong)
    result = reg.register(source, target)  # a polish, not a search: a wrong estimate stays wrong
    assert se3.translation_error(result.transform, truth) > 3.0
    assert se3.translation_error(result.transform, wrong) < 2.0
    reg.solve = _solving_to(truth @ se3.make(se3.rot_z(np.radians(0.1)), [0.04, -0.03, 0.0]))
    result = reg.register(source, target)  # centimetres off: the overlap share cannot improve, the RMS can
    assert result.extras["icp_refined"] and se3.translation_error(result.transform, truth) < 0.02
    plain = LCRNetLGR(checkpoint=tiny_checkpoint)
    plain.solve = _solving_to(close)
    assert se3.translation_error(plain.register(source, target).transform, close) < 1e-6
    with pytest.raises(ConfigError, match="icp_refine"):
        LCRNetRANSAC(checkpoint=tiny_checkpoint, icp_refine=[1.0, 0.0])


def test_a_polish_that_moves_beyond_its_reach_keeps_the_solvers_pose(tiny_checkpoint, shifted):
    """ICP from a wrong match drags the pose metres to a wrong minimum; a polish moving the
    translation farther than icp_refine_max_shift is dropped."""
    source, target, truth = shifted
    off = truth @ se3.make(translation=[1.5, 0.0, 0.0])
    far = LCRNetLGR(checkpoint=tiny_checkpoint, icp_refine=[3.0, 1.0, 0.5], icp_refine_max_shift=0)
    far.solve = _solving_to(off)
    result = far.register(source, target)  # 0: no limit, the polish walks the 1.5 m to the truth
    assert result.extras["icp_refined"] and se3.translation_error(result.transform, truth) < 0.05
    near = LCRNetLGR(checkpoint=tiny_checkpoint, icp_refine=[3.0, 1.0, 0.5], icp_refine_max_shift=0.5)
    near.solve = _solving_to(off)
    result = near.register(source, target)
    assert not result.extras["icp_refined"] and se3.translation_error(result.transform, off) < 1e-6
    default = LCRNetLGR(checkpoint=tiny_checkpoint, icp_refine=[3.0, 1.0, 0.5])
    assert default.icp_refine_max_shift == 0.0  # off: a polish may walk as far as it converges
    with pytest.raises(ConfigError, match="icp_refine_max_shift"):
        LCRNetLGR(checkpoint=tiny_checkpoint, icp_refine=[1.0], icp_refine_max_shift=-1.0)


def test_ransac_fallback_replaces_a_low_scoring_lgr_pose(tiny_checkpoint, shifted):
    source, target, truth = shifted
    wrong = truth @ se3.make(se3.rot_z(np.radians(90.0)), [6.0, 0.0, 0.0])
    reg = LCRNetLGR(checkpoint=tiny_checkpoint, score="fitness", ransac_fallback=0.5, ransac_iterations=2000)
    reg.solve = _solving_to(wrong)
    result = reg.register(source, target)
    assert result.extras["solver"] == "ransac" and "solver_fallback" in result.extras["timings"]
    assert se3.translation_error(result.transform, truth) < 0.05 and result.score > 0.5
    reg.solve = _solving_to(truth)  # a good LGR pose: no second estimator runs
    result = reg.register(source, target)
    assert result.extras["solver"] == "lgr" and "solver_fallback" not in result.extras["timings"]
    plain = LCRNetLGR(checkpoint=tiny_checkpoint, score="fitness")
    plain.solve = _solving_to(wrong)
    assert se3.translation_error(plain.register(source, target).transform, wrong) < 1e-6
    with pytest.raises(ConfigError, match="ransac_iterations"):
        LCRNetLGR(checkpoint=tiny_checkpoint, ransac_iterations=0)


def test_lcrnet_lgr_fine_config_is_lgr_with_the_fine_polish_and_fallback(tiny_checkpoint, shifted):
    node = config.compose("lcrnet_lgr_fine", [f"checkpoint={tiny_checkpoint}"], group="registration")
    reg = load_registry().build("registration", node)
    assert isinstance(reg, LCRNetLGR) and reg.max_range == 50.0  # the rest comes from lcrnet_lgr.yaml
    assert reg.icp_refine == [3.0, 1.5, 1.0, 0.5] and reg.icp_refine_voxel == 0.1
    assert reg.score_kind == "fitness" and reg.ransac_fallback == 0.41 and reg.parallel_scans
    source, target, truth = shifted
    assert se3.translation_error(reg.register(source, target).transform, truth) < 0.05


def _ground_and_far_walls(rng: np.random.Generator) -> np.ndarray:
    """Flat ground within 12 m (slides freely in x, y and yaw) and two walls 20-30 m away that pin them."""
    r, a = 12.0 * np.sqrt(rng.random(6000)), rng.uniform(0, 2 * np.pi, 6000)
    ground = np.c_[r * np.cos(a), r * np.sin(a), np.zeros(6000)]
    wall_x = np.c_[np.full(3000, 25.0), rng.uniform(-10, 10, 3000), rng.uniform(0, 4, 3000)]
    wall_y = np.c_[rng.uniform(-10, 10, 3000), np.full(3000, 22.0), rng.uniform(0, 4, 3000)]
    return np.vstack([ground, wall_x, wall_y]).astype(np.float32)


def test_icp_refine_on_the_whole_scan_uses_what_the_crop_leaves_out(tiny_checkpoint):
    source = Scan(_ground_and_far_walls(np.random.default_rng(3)), index=200)
    target = Scan(source.points.copy(), index=201)  # the same place: the truth is the identity
    close = se3.make(se3.rot_z(np.radians(1.0)), [0.3, -0.25, 0.0])  # the network's estimate, a little off
    errors = {}
    for voxel in (None, 0.4):
        reg = LCRNetLGR(checkpoint=tiny_checkpoint, max_range=15.0, icp_refine=[1.0, 0.5], icp_refine_voxel=voxel)
        reg.solve = _solving_to(close)
        errors[voxel] = float(np.linalg.norm(reg.register(source, target).transform[:3, 3]))
    assert errors[None] > 0.2  # the cropped ground cannot say where along it the scans sit
    assert errors[0.4] < 0.05
    with pytest.raises(ConfigError, match="icp_refine_voxel"):
        LCRNetLGR(checkpoint=tiny_checkpoint, icp_refine_voxel=0.0)


def test_parallel_scans_give_the_serial_result_and_raise_the_helpers_error(tiny_checkpoint, street_scans):
    """The source prepared on the helper thread: the same pose, score and cached entries as one thread;
    a failure there reaches the caller."""
    places, revisit = street_scans
    results = {}
    for parallel in (False, True):
        common.clear()
        reg = LCRNetLGR(checkpoint=tiny_checkpoint, icp_refine=[1.0, 0.5], icp_refine_voxel=0.4,
                        parallel_scans=parallel)
        source, target = Scan(revisit.points.copy(), index=1), Scan(places[0].points.copy(), index=2)
        results[parallel] = reg.register(source, target)
        assert all(("scan_cloud", 0.4, 1.0) in reg.entry(s).extra and "tree" in reg.entry(s).extra
                   for s in (source, target))
    # the network's outputs are bit-identical; Open3D's ICP sums over its OpenMP threads in any order
    np.testing.assert_allclose(results[True].transform, results[False].transform, atol=1e-9)
    assert results[True].score == pytest.approx(results[False].score, abs=1e-9)
    assert results[True].inliers == results[False].inliers
    assert reg._helper is not None and pickle.loads(pickle.dumps(reg))._helper is None
    with pytest.raises(DataError, match="max_range"):  # the source, on the helper, has no point within 5 m
        far = Scan(revisit.points[np.hypot(*revisit.points[:, :2].T) > 10.0].copy(), index=3)
        LCRNetLGR(checkpoint=tiny_checkpoint, max_range=5.0).register(far, places[0])


def test_threads_asking_for_one_scan_share_one_encoding(tiny_checkpoint, street_scans, monkeypatch):
    """The cache does not hold its lock while encoding: a second thread asking for the scan being
    encoded waits for that encoding instead of encoding it again, and gets the same entry."""
    import threading

    model = common.load_model(tiny_checkpoint)
    cache = common.FeatureCache(size=4)
    scan = Scan(street_scans[0][0].points.copy(), index=7)
    started, release = threading.Event(), threading.Event()
    encode = common.encode

    def slow_encode(model, points, *args, **kwargs):
        if points is scan.points:  # only the first scan's encoding is held back
            started.set()
            assert release.wait(10)
        return encode(model, points, *args, **kwargs)

    monkeypatch.setattr(common, "encode", slow_encode)
    got = []
    first = threading.Thread(target=lambda: got.append(cache.get(model, scan)))
    first.start()
    assert started.wait(10)
    second = threading.Thread(target=lambda: got.append(cache.get(model, scan)))
    second.start()
    other = cache.get(model, Scan(street_scans[0][1].points.copy(), index=8))  # not blocked by the first
    assert other.features.descriptor.shape == (model.config.global_dim,)
    assert first.is_alive() and second.is_alive() and not got  # both still wait for the held encoding
    release.set()
    first.join(10)
    second.join(10)
    assert len(got) == 2 and got[0] is got[1] and cache.encoded == 2
