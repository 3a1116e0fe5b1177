import pytest
import torch

from lcr_core.lcrnet.global_head import NetVLAD


def test_netvlad_descriptor_is_unit_norm_and_batched_per_cloud():
    torch.manual_seed(0)
    head = NetVLAD(in_dim=32, clusters=8, out_dim=16)
    feats = torch.randn(70, 32) * 5
    lengths = torch.tensor([30, 40])
    out = head(feats, lengths)
    assert out.shape == (2, 16)
    assert torch.allclose(out.norm(dim=1), torch.ones(2), atol=1e-5)
    assert torch.allclose(out[1], head(feats[30:])[0], atol=1e-5)  # clouds do not mix
    assert not torch.allclose(out[0], out[1])


def test_netvlad_ignores_point_order_and_feature_scale():
    torch.manual_seed(1)
    head = NetVLAD(in_dim=16, clusters=4, out_dim=8)
    feats = torch.randn(50, 16)
    perm = torch.randperm(50)
    assert torch.allclose(head(feats), head(feats[perm]), atol=1e-5)
    assert torch.allclose(head(feats), head(feats * 3.0), atol=1e-5)  # features are L2-normalised first


def test_context_gating_gets_gradients():
    head = NetVLAD(in_dim=16, clusters=4, out_dim=8)
    head(torch.randn(20, 16))[0, 0].backward()
    assert all(p.grad is not None for p in head.parameters())


def _training_vlads(head: NetVLAD, scans: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.cat([head.vlad(torch.randn(40, head.centroids.shape[1], generator=g) + torch.randn(1, 1, generator=g))
                      for _ in range(scans)])


def test_whitening_decorrelates_the_training_descriptors_and_keeps_the_head_shape():
    torch.manual_seed(2)
    head = NetVLAD(in_dim=8, clusters=4, out_dim=6)
    vlads = _training_vlads(head, 50)
    assert vlads.shape == (50, 32)
    info = head.init_whitening(vlads)
    assert info["scans"] == 50 and 0.0 < info["explained"] < 1.0
    y = head.proj(vlads)  # (50, 6): centred, unit variance per direction, uncorrelated
    assert torch.allclose(y.mean(0), torch.zeros(6), atol=1e-5)
    assert torch.allclose(y.T @ y, torch.eye(6), atol=1e-4)
    # the gate starts neutral: the descriptor is the normalised whitened projection
    out = head(torch.randn(30, 8))
    assert torch.allclose(out.norm(dim=1), torch.ones(1), atol=1e-5)
    assert torch.equal(head.gate.weight, torch.zeros_like(head.gate.weight))


def test_whitening_refuses_too_few_scans_and_wrong_shapes():
    head = NetVLAD(in_dim=8, clusters=4, out_dim=6)
    with pytest.raises(ValueError, match="6 scans for 6 output dimensions"):
        head.init_whitening(_training_vlads(head, 6))
    with pytest.raises(ValueError, match=r"must be \(B, 32\)"):
        head.init_whitening(torch.randn(50, 31))
    with pytest.raises(ValueError, match="fewer than 6 directions"):
        head.init_whitening(_training_vlads(head, 3).repeat(10, 1))
