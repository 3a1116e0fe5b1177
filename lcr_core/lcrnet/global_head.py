"""Global descriptor: NetVLAD over the L2-normalised S4 features, projection, context gating, L2 norm."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

Tensor = torch.Tensor


class NetVLAD(nn.Module):
    """Soft-assign features to K clusters, sum residuals, normalise per cluster and overall, then
    project to `out_dim` and gate: y = sigmoid(W y + b) * y (context gating), L2-normalised.

    The constructor's random clusters are not usable as they stand: unit features through a
    default-initialised `assign` give logits of std ~0.05, a uniform soft assignment, and every
    cloud's VLAD is then (mean feature - centroid_k) for all k: descriptors of all places are
    nearly identical (cos > 0.99), which a squared-distance triplet cannot pull apart (its
    gradient is proportional to the descriptor differences). `init_from_features` places the
    clusters on real features first, as NetVLAD does."""

    def __init__(self, in_dim: int = 1024, clusters: int = 64, out_dim: int = 256, gating: bool = True):
        super().__init__()
        self.assign = nn.Linear(in_dim, clusters)
        self.centroids = nn.Parameter(torch.randn(clusters, in_dim) / in_dim**0.5)
        self.proj = nn.Linear(clusters * in_dim, out_dim)
        self.gate = nn.Linear(out_dim, out_dim) if gating else None

    def soft_assignment(self, feats: Tensor) -> Tensor:
        """(N, D) features -> (N, K) soft assignment of each (L2-normalised) feature to the clusters."""
        return torch.softmax(self.assign(F.normalize(feats, dim=1)), dim=1)

    def vlad(self, feats: Tensor, lengths: Tensor | None = None) -> Tensor:
        """(N, D) features of stacked clouds -> (B, K * D) VLAD vectors, normalised per cluster and
        overall: what the projection reads."""
        lengths = torch.tensor([len(feats)]) if lengths is None else lengths
        x = F.normalize(feats, dim=1)
        soft = torch.softmax(self.assign(x), dim=1)  # (N, K)
        out = []
        for xb, ab in zip(torch.split(x, lengths.tolist()), torch.split(soft, lengths.tolist())):
            vlad = ab.T @ xb - ab.sum(0)[:, None] * self.centroids  # (K, D)
            out.append(F.normalize(F.normalize(vlad, dim=1).flatten(), dim=0))
        return torch.stack(out)

    def forward(self, feats: Tensor, lengths: Tensor | None = None) -> Tensor:
        """(N, D) features of stacked clouds -> (B, out_dim) unit descriptors (B = len(lengths))."""
        y = self.proj(self.vlad(feats, lengths))
        if self.gate is not None:
            y = y * torch.sigmoid(self.gate(y))
        return F.normalize(y, dim=1)

    @torch.no_grad()
    def init_from_features(self, feats: Tensor | list[Tensor], sharpness: float = 100.0, max_points: int = 20000,
                           seed: int = 0) -> dict[str, float]:
        """Data-driven start (NetVLAD's): k-means centroids of the normalised features, and the
        assignment tied to them, a_k(x) = softmax_k(-alpha |x - c_k|^2), with alpha such that a
        feature's nearest centroid gets on average `sharpness` times the weight of its second
        nearest. The projection bias is zeroed: a shared offset only makes all descriptors alike.
        Returns {'alpha', 'entropy' (mean assignment entropy / log K, 1 = uniform)}."""
        from scipy.cluster.vq import kmeans2

        x = torch.cat(list(feats)) if isinstance(feats, (list, tuple)) else feats
        x = F.normalize(x.detach().float().cpu(), dim=1)
        k = self.centroids.shape[0]
        if len(x) < k:
            raise ValueError(f"NetVLAD.init_from_features: {len(x)} features for {k} clusters")
        rng = np.random.default_rng(seed)
        sample = x[rng.choice(len(x), min(len(x), max_points), replace=False)]
        centroids, _ = kmeans2(sample.double().numpy(), k, iter=20, minit="++", seed=seed)
        c = torch.as_tensor(centroids, dtype=torch.float32)
        d2 = torch.cdist(sample, c).pow(2)
        nearest = d2.topk(2, dim=1, largest=False).values
        gap = float((nearest[:, 1] - nearest[:, 0]).mean())
        alpha = math.log(sharpness) / max(gap, 1e-6)
        dev = self.centroids.device
        self.centroids.copy_(c.to(dev))
        self.assign.weight.copy_((2.0 * alpha * c).to(dev))
        self.assign.bias.copy_((-alpha * (c * c).sum(1)).to(dev))
        self.proj.bias.zero_()
        soft = self.soft_assignment(sample.to(dev))
        entropy = float(-(soft * soft.clamp_min(1e-12).log()).sum(1).mean()) / math.log(k)
        return {"alpha": alpha, "entropy": entropy}

    @torch.no_grad()
    def init_whitening(self, vlads: Tensor) -> dict[str, float]:
        """The projection as the PCA whitening of (B, K * D) VLAD vectors of training scans: centred,
        onto their `out_dim` leading principal directions, each divided by its singular value (Jegou
        and Chum, ECCV 2012). Unwhitened, a few directions shared by all places (ground, density)
        carry most of the squared distance; whitened, every direction of place-to-place variation
        weighs alike. The gate starts neutral (weights 0: a constant factor that the final L2 norm
        removes). Returns {'scans', 'explained' (variance share of the kept directions)}."""
        v = vlads.detach().double().cpu()
        d = self.proj.out_features
        if v.ndim != 2 or v.shape[1] != self.proj.in_features:
            raise ValueError(f"NetVLAD.init_whitening: VLAD vectors must be (B, {self.proj.in_features}), "
                             f"got {tuple(v.shape)}")
        if len(v) <= d:
            raise ValueError(f"NetVLAD.init_whitening: {len(v)} scans for {d} output dimensions; "
                             f"the whitening needs more scans than dimensions")
        mean = v.mean(0)
        _, sing, vt = torch.linalg.svd(v - mean, full_matrices=False)
        if not bool(sing[d - 1] > 1e-9 * sing[0]):
            raise ValueError(f"NetVLAD.init_whitening: the VLAD vectors span fewer than {d} directions")
        w = vt[:d] / sing[:d, None]
        dev, dt = self.proj.weight.device, self.proj.weight.dtype
        self.proj.weight.copy_(w.to(dev, dt))
        self.proj.bias.copy_((-(w @ mean)).to(dev, dt))
        if self.gate is not None:
            self.gate.weight.zero_()
            self.gate.bias.zero_()
        return {"scans": len(v), "explained": float((sing[:d] ** 2).sum() / (sing ** 2).sum())}


def assignment_entropy(head: NetVLAD, feats: Tensor) -> float:
    """Mean entropy of the soft assignment of `feats`, divided by log K: 1 is uniform (no cluster
    structure), 0 one-hot."""
    with torch.no_grad():
        soft = head.soft_assignment(feats)
        return float(-(soft * soft.clamp_min(1e-12).log()).sum(1).mean()) / math.log(soft.shape[1])


__all__ = ["NetVLAD", "assignment_entropy"]
