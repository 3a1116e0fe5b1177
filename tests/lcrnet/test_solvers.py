"""Weighted Kabsch, LGR and RANSAC over correspondences."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lcr_core.geometry.solvers import (
    inlier_mask,
    lgr,
    ransac,
    refine_point_to_plane,
    reliability_score,
    weighted_kabsch,
)


def _random_T(seed: int, dtype=torch.float64) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    T[:3, 3] = rng.uniform(-10, 10, 3)
    return torch.tensor(T, dtype=dtype)


def _apply(T, p):
    return p @ T[:3, :3].T + T[:3, 3]


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-9), (torch.float32, 1e-5)])
def test_kabsch_recovers_random_transforms_batched(dtype, tol):
    g = torch.Generator().manual_seed(0)
    Ts = torch.stack([_random_T(s, dtype) for s in range(8)])
    src = torch.randn(8, 50, 3, generator=g, dtype=dtype) * 5
    tgt = torch.stack([_apply(T, s) for T, s in zip(Ts, src)])
    est = weighted_kabsch(src, tgt)
    assert est.shape == (8, 4, 4) and est.dtype == dtype
    assert (est - Ts).abs().max() < tol * 10  # translation of ~10 m: relative 1e-5 on float32
    assert (est[:, :3, :3] - Ts[:, :3, :3]).abs().max() < tol


def test_kabsch_unbatched_and_weights_ignore_outliers():
    T = _random_T(3)
    src = torch.randn(40, 3, dtype=torch.float64)
    tgt = _apply(T, src)
    tgt[:10] += torch.randn(10, 3, dtype=torch.float64) * 3  # corrupted, weight 0
    w = torch.ones(40, dtype=torch.float64)
    w[:10] = 0
    est = weighted_kabsch(src, tgt, w)
    assert est.shape == (4, 4)
    assert (est - T).abs().max() < 1e-9
    assert (weighted_kabsch(src, tgt) - T).abs().max() > 1e-2  # unweighted is pulled away


def test_kabsch_reflection_case():
    # planar points: the covariance is rank 2 and a naive SVD solution may be a mirror
    T = _random_T(4)
    g = torch.Generator().manual_seed(1)
    src = torch.randn(30, 3, generator=g, dtype=torch.float64)
    src[:, 2] = 0.0
    est = weighted_kabsch(src, _apply(T, src))
    assert torch.linalg.det(est[:3, :3]) == pytest.approx(1.0, abs=1e-9)
    assert (est - T).abs().max() < 1e-9
    # a truly mirrored target has no rotation fitting it: the result must still be a rotation
    mirrored = torch.randn(30, 3, generator=g, dtype=torch.float64)
    est = weighted_kabsch(mirrored, mirrored * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))
    assert torch.linalg.det(est[:3, :3]) == pytest.approx(1.0, abs=1e-9)


def _matches(seed: int, n: int = 2000, outlier_ratio: float = 0.6, patches: int = 50, noise: float = 0.02):
    """Matches grouped in patch pairs; whole patch pairs are wrong (as when nodes mismatch) plus
    scattered wrong matches inside good ones, `outlier_ratio` wrong overall."""
    g = torch.Generator().manual_seed(seed)
    T = _random_T(seed, torch.float32)
    a = torch.rand(n, 3, generator=g) * torch.tensor([60.0, 60.0, 6.0])
    b = _apply(T, a) + torch.randn(n, 3, generator=g) * noise
    patch = torch.arange(n) % patches
    bad_patch = torch.zeros(patches, dtype=torch.bool)
    bad_patch[torch.randperm(patches, generator=g)[:round(patches * (outlier_ratio - 0.1) / 0.9)]] = True
    wrong = bad_patch[patch] | (torch.rand(n, generator=g) < 0.1)
    b[wrong] = torch.rand(int(wrong.sum()), 3, generator=g) * torch.tensor([60.0, 60.0, 6.0])
    scores = torch.rand(n, generator=g) * 0.5 + 0.5 * (~wrong).float()
    return a, b, scores, patch, T, wrong


def test_lgr_recovers_transform_with_60_percent_outliers():
    a, b, scores, patch, T, wrong = _matches(0)
    assert 0.5 < wrong.float().mean() < 0.7
    est, n, mask = lgr(a, b, scores, patch, inlier_threshold=0.45, refine_iters=5, return_inliers=True)
    assert (est[:3, :3] - T[:3, :3]).abs().max() < 2e-3
    assert (est[:3, 3] - T[:3, 3]).abs().max() < 2e-2
    assert n == int(mask.sum())
    assert n >= int((~wrong).sum()) - 5 and n <= int((~wrong).sum()) + 20
    assert (mask & ~wrong).sum() >= 0.99 * (~wrong).sum()


def test_lgr_degenerate_inputs():
    eye, n = lgr(torch.zeros(2, 3), torch.ones(2, 3), torch.ones(2), torch.zeros(2, dtype=torch.long))
    assert torch.equal(eye, torch.eye(4)) and n == 0
    # no patch pair with three matches: falls back to all matches as one hypothesis
    T = _random_T(7, torch.float32)
    a = torch.randn(20, 3) * 5
    est, n = lgr(a, _apply(T, a), torch.ones(20), torch.arange(20))
    assert n == 20 and (est - T).abs().max() < 1e-4


def _yaw_pose(deg: float, t: list[float]) -> torch.Tensor:
    T = torch.eye(4)
    T[:3, :3] = torch.tensor(Rotation.from_euler("z", deg, degrees=True).as_matrix(), dtype=torch.float32)
    T[:3, 3] = torch.tensor(t)
    return T


def _rre_rte(est: torch.Tensor, T: torch.Tensor) -> tuple[float, float]:
    R = (est[:3, :3].T @ T[:3, :3]).double()
    return float(np.degrees(np.arccos(np.clip((float(torch.trace(R)) - 1) / 2, -1, 1)))), float((est - T)[:3, 3].norm())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lgr_patch_pair_hypotheses_find_the_pose_no_single_patch_gives(seed):
    """Twelve right patch pairs, 3 m across, with half their matches metres off (local mismatches),
    and five clean patch pairs of one wrong pose: no single right patch pins the rotation well enough
    for its inliers to be counted, so the paper's LGR takes the wrong structure; two right patches
    tens of metres apart pin it."""
    g = torch.Generator().manual_seed(seed)
    T, wrong_pose = _yaw_pose(67.0, [-5.0, 5.0, 0.0]), _yaw_pose(80.0, [3.0, -2.0, 0.0])
    a, b, patch = [], [], []
    for k in range(17):
        centre = (torch.rand(3, generator=g) - 0.5) * torch.tensor([60.0, 60.0, 4.0])
        pa = centre + (torch.rand(20, 3, generator=g) - 0.5) * 3.0
        if k < 12:
            off = (torch.rand(20, 3, generator=g) - 0.5) * 2.4 * (torch.rand(20, 1, generator=g) < 0.5)
            pb = _apply(T, pa) + off
        else:
            pb = _apply(wrong_pose, pa) + torch.randn(20, 3, generator=g) * 0.05
        a.append(pa), b.append(pb), patch.append(torch.full((20,), k))
    a, b, patch = torch.cat(a), torch.cat(b), torch.cat(patch)
    scores = torch.ones(len(a))
    paper_rre, _ = _rre_rte(lgr(a, b, scores, patch, patch_pairs=0)[0], T)
    rre, rte = _rre_rte(lgr(a, b, scores, patch, patch_pairs=32)[0], T)
    assert paper_rre > 5.0
    assert rre < 0.2 and rte < 0.05


def test_point_to_plane_refinement_ignores_offsets_along_the_surfaces():
    """Matches on a ground plane and three walls, each b sampled 0.1 m off along its own surface (two
    scans' samplings of one surface): point-to-point Kabsch follows the offsets, the plane distances
    do not."""
    g = torch.Generator().manual_seed(0)
    T = _yaw_pose(30.0, [2.0, -1.0, 0.3])
    planes = [  # (normal, point on the plane, two in-plane directions)
        ([0.0, 0.0, 1.0], [0.0, 0.0, -1.8], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        ([1.0, 0.0, 0.0], [12.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.0, 1.0, 0.0], [0.0, -9.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.7071, 0.7071, 0.0], [-10.0, -10.0, 0.0], [0.7071, -0.7071, 0.0], [0.0, 0.0, 1.0]),
    ]
    a, b, normals = [], [], []
    for n, p0, u, v in planes:
        n, p0, u, v = (torch.tensor(x) for x in (n, p0, u, v))
        st = (torch.rand(300, 2, generator=g) - 0.5) * 16.0
        pa = p0 + st[:, :1] * u + st[:, 1:] * v
        shifted = pa + 0.1 * u + 0.05 * v + (torch.rand(300, 1, generator=g) - 0.5) * 0.1 * u
        a.append(pa), b.append(_apply(T, shifted)), normals.append((T[:3, :3] @ n).expand(300, 3))
    a, b, normals = torch.cat(a), torch.cat(b), torch.cat(normals)
    scores = torch.ones(len(a))
    start = weighted_kabsch(a, b, scores)
    assert _rre_rte(start, T)[1] > 0.03
    rre, rte = _rre_rte(refine_point_to_plane(a, b, normals, scores, start, threshold=0.45, point_weight=0.0), T)
    assert rte < 0.005 and rre < 0.02
    est = lgr(a, b, scores, torch.arange(len(a)) // 50, normals_b=normals, point_weight=0.0)[0]
    assert _rre_rte(est, T)[1] < 0.01


def test_ransac_recovers_transform_with_60_percent_outliers_and_is_deterministic():
    a, b, _, _, T, wrong = _matches(1, n=1000)
    est, n = ransac(a, b, threshold=0.3, iterations=3000, sample_size=4, seed=3)
    assert (est[:3, :3] - T[:3, :3]).abs().max() < 3e-3
    assert (est[:3, 3] - T[:3, 3]).abs().max() < 3e-2
    assert abs(n - int((~wrong).sum())) <= 10
    again, n2 = ransac(a, b, threshold=0.3, iterations=3000, sample_size=4, seed=3)
    assert torch.equal(est, again) and n == n2


def test_ransac_with_too_few_iterations_fails_on_heavy_outliers():
    # a check that the iterations matter: one sample rarely lands on four inliers at 95% outliers
    a, b, _, _, T, wrong = _matches(2, n=600, outlier_ratio=0.95)
    est, n = ransac(a, b, iterations=1, seed=0)
    assert n < int((~wrong).sum())


def test_reliability_score_and_inlier_mask():
    scores = torch.tensor([0.9, 0.1, 0.5, 0.7])
    mask = torch.tensor([True, False, True, False])
    assert reliability_score(scores, mask) == pytest.approx(0.7)
    assert reliability_score(scores, torch.zeros(4, dtype=torch.bool)) == 0.0
    a = torch.zeros(3, 3)
    b = torch.tensor([[0.0, 0, 0], [0.5, 0, 0], [0.1, 0, 0]])
    assert inlier_mask(a, b, torch.eye(4), 0.3).tolist() == [True, False, True]


def test_solver_benchmark_runs_small():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_solvers.py"
    spec = importlib.util.spec_from_file_location("bench_solvers", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    res = bench.run(matches=600, patches=20, ransac_iterations=5000, sinkhorn_patches=4, patch_size=16,
                    sinkhorn_iters=10, repeats=1)
    assert res["lgr_rre_deg"] < 0.5 and res["ransac_rre_deg"] < 0.5
    assert res["lgr_s"] < res["ransac_s"]
    assert res["sinkhorn_dense_max_abs_diff"] < 1e-3 and res["sinkhorn_sparse_max_abs_diff"] < 1e-3
