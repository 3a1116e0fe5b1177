"""The fast inference paths of the pyramid and the KPEncoder (issue 8) give the results of a
straightforward reference: the same neighbour sets, features within 1e-4 relative."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.distance import cdist

from lcr_core.lcrnet import checkpoint
from lcr_core.lcrnet.preprocess import build_pyramid
from lcr_core.nn import kpconv_kernels, ops
from lcr_core.nn.kpconv import Influence, KPConv
from tests.lcrnet.model_fixtures import synthetic_pair

WEIGHTS = Path(__file__).resolve().parents[2] / "weights" / "lcrnet_sim.pt"
compiled = pytest.mark.skipif(not kpconv_kernels.available(), reason="numba is not installed (optional)")


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.double() - b.double()).abs().max() / b.double().abs().max().clamp(min=1e-12))


def _reference_kpconv(conv: KPConv, q: torch.Tensor, s: torch.Tensor, f: torch.Tensor, nb: torch.Tensor) -> torch.Tensor:
    """The definition, in float64, with every (query, neighbour, kernel point) difference materialised."""
    q, s, f = q.double(), s.double(), f.double()
    kp, w = conv.kernel_points.double(), conv.weights.double()
    out = torch.zeros(len(q), conv.out_dim, dtype=torch.float64)
    for i in range(len(q)):
        valid = nb[i][nb[i] < len(s)]
        d = ((s[valid][:, None, :] - q[i] - kp[None]) ** 2).sum(-1).sqrt()  # (H, K)
        infl = torch.clamp(1.0 - d / conv.sigma, min=0.0)
        out[i] = torch.einsum("hk,hc,kco->o", infl, f[valid], w) / max(len(valid), 1)
    return out


def test_neighbour_search_matches_brute_force_and_shares_trees():
    rng = np.random.default_rng(0)
    clouds = [rng.uniform(-4, 4, (700, 3)).astype(np.float32), rng.uniform(-4, 4, (500, 3)).astype(np.float32)]
    points, lengths = ops.stack_clouds(clouds)
    sub, sub_len = ops.grid_subsample(points, lengths, 1.0)
    radius, limit = 1.2, 12
    many = ops.radius_neighbors_many([(points, lengths), (sub, sub_len)], points, lengths, radius, limit)
    for queries, q_len, got in ((points, lengths, many[0]), (sub, sub_len, many[1])):
        assert torch.equal(got, ops.radius_neighbors(queries, points, q_len, lengths, radius, limit))
        q_off, s_off = [0, *np.cumsum(q_len.numpy())], [0, *np.cumsum(lengths.numpy())]
        for b in range(2):
            d = cdist(queries[q_off[b]:q_off[b + 1]].numpy(), points[s_off[b]:s_off[b + 1]].numpy())
            for row, dist in zip(got[q_off[b]:q_off[b + 1]], d):
                inside = np.flatnonzero(dist <= radius)
                want = set((inside[np.argsort(dist[inside], kind="stable")][:limit] + s_off[b]).tolist())
                assert set(row[row < len(points)].tolist()) == want


def test_pyramid_without_upsampling_computes_the_same_indices_on_demand():
    a, _, _ = synthetic_pair()
    eager = build_pyramid([a], neighbor_limits=[10, 12, 14, 16])
    lazy = build_pyramid([a], neighbor_limits=[10, 12, 14, 16], upsampling=False)
    assert lazy.upsampling is None
    for x, y in zip(eager.neighbors + eager.subsampling, lazy.neighbors + lazy.subsampling):
        assert torch.equal(x, y)
    assert all(torch.equal(x, y) for x, y in zip(eager.upsampling, lazy.upsampling_indices()))


@pytest.mark.parametrize("path", ["compiled", "tensor"])
def test_kpconv_inference_paths_match_the_definition(path, monkeypatch):
    if path == "compiled" and not kpconv_kernels.available():
        pytest.skip("numba is not installed (optional)")
    if path == "tensor":
        monkeypatch.setattr(kpconv_kernels, "available", lambda: False)
    g = torch.Generator().manual_seed(3)
    s = torch.rand(400, 3, generator=g) * 5.0
    n = torch.tensor([400])
    q, m = ops.grid_subsample(s, n, 0.8)
    f = torch.randn(400, 6, generator=g)
    conv = KPConv(6, 5, radius=1.4, sigma=0.7)
    nb = ops.radius_neighbors(q, s, m, n, 1.4, 14)
    ref = _reference_kpconv(conv, q, s, f, nb)
    with torch.no_grad():
        prepared = conv.prepare(q, s, nb)
        assert isinstance(prepared, Influence) == (path == "compiled")
        for influence in (None, prepared, conv.influence(q, s, nb)):
            assert _rel(conv(q, s, f, nb, influence), ref) < 1e-4


@compiled
def test_compiled_influence_equals_the_tensor_influence_and_its_sparse_form(monkeypatch):
    g = torch.Generator().manual_seed(4)
    p = torch.rand(300, 3, generator=g) * 6.0
    n = torch.tensor([300])
    nb = ops.radius_neighbors(p, p, n, n, 1.5, 16)
    conv = KPConv(2, 2, radius=1.5, sigma=0.7)
    with torch.no_grad():
        prepared = conv.prepare(p, p, nb)
        monkeypatch.setattr(kpconv_kernels, "available", lambda: False)
        tensor = conv.influence(p, p, nb)
    dense = prepared.dense
    assert dense.shape == tensor.shape == (300, 16, 15)
    assert (dense - tensor).abs().max() < 1e-5 and (dense[nb == 300] == 0).all()
    ptr, e_n, e_k, e_w = prepared.sparse
    assert ptr[-1] == len(e_w) == int((dense > 0).sum()) and (e_w > 0).all()
    rebuilt = torch.zeros(300, 15, 300 + 1)  # (query, kernel point, support): the entries, scattered
    rows = np.repeat(np.arange(300), np.diff(ptr))
    rebuilt[rows, e_k, e_n] = torch.from_numpy(e_w)
    expected = torch.zeros(300, 15, 301).scatter_add_(2, nb[:, None, :].expand(-1, 15, -1), dense.transpose(1, 2))
    assert torch.equal(rebuilt, expected)


@compiled
@pytest.mark.skipif(not WEIGHTS.is_file(), reason="the shipped checkpoint is not in this checkout")
def test_shipped_checkpoint_encodes_the_same_on_both_paths(monkeypatch):
    model = checkpoint.load(WEIGHTS).eval()
    a, _, _ = synthetic_pair()
    with torch.no_grad():
        fast = model.encode(model.pyramid(a), dense=True)
        monkeypatch.setattr(kpconv_kernels, "available", lambda: False)
        slow = model.encode(model.pyramid(a), dense=True)
    assert len(fast.points) > 500
    assert _rel(fast.coarse_feats, slow.coarse_feats) < 1e-4
    assert _rel(fast.dense, slow.dense) < 1e-4
    assert _rel(fast.descriptor, slow.descriptor) < 1e-4


@compiled
def test_compiled_group_norm_and_max_pool_equal_the_tensor_ops(monkeypatch):
    from lcr_core.nn.kpconv import GroupNorm

    g = torch.Generator().manual_seed(5)
    x = torch.randn(500, 24, generator=g) * 3.0 + 1.5
    norm = GroupNorm(8, 24)
    with torch.no_grad():
        norm.norm.weight.uniform_(0.5, 2.0, generator=g)
        norm.norm.bias.uniform_(-1.0, 1.0, generator=g)
    nb = torch.randint(0, 501, (300, 9), generator=g)  # 500: the shadow index
    with torch.no_grad():
        fused = [norm.fused(x, act) for act in (torch.nn.LeakyReLU(0.1), torch.nn.Identity())]
        pooled = ops.max_pool(x, nb)
        monkeypatch.setattr(kpconv_kernels, "available", lambda: False)
        want = [torch.nn.functional.leaky_relu(norm(x), 0.1), norm(x)]
        want_pooled = ops.max_pool(x, nb)
    for got, ref in zip(fused, want):
        assert _rel(got, ref) < 1e-5
    assert torch.equal(pooled, want_pooled)
