"""Rigid kernel point convolution (KPConv) with linear influence, and the residual blocks built on it."""

from __future__ import annotations

import math

import torch
from torch import nn

from lcr_core.nn.ops import gather_padded, max_pool

Tensor = torch.Tensor

# Shadow neighbours sit this far away, so their influence on every kernel point is exactly zero.
_FAR = 1.0e6


def kernel_layout(kernel_size: int = 15) -> Tensor:
    """A fixed, dispersed unit-scale layout: the centre, the 6 cube faces, the 8 cube corners.

    Both shells lie on one sphere, so each kernel point covers a similar share of the ball."""
    if kernel_size != 15:
        raise ValueError(f"only the 15-point kernel layout is provided, got kernel_size={kernel_size}")
    faces = torch.cat([torch.eye(3), -torch.eye(3)], 0)
    corners = torch.tensor([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])
    corners = corners / math.sqrt(3.0)
    return torch.cat([torch.zeros(1, 3), faces, corners], 0)


class KPConv(nn.Module):
    """out_i = (1 / |N_i|) sum_{j in N_i} sum_k max(0, 1 - |p_j - x_i - k_k| / sigma) f_j W_k."""

    def __init__(self, in_dim: int, out_dim: int, radius: float, sigma: float, kernel_size: int = 15,
                 kernel_extent: float = 0.66):
        super().__init__()
        self.in_dim, self.out_dim, self.radius, self.sigma = in_dim, out_dim, radius, sigma
        # The outer shell at 2/3 of the radius (as in KPConv) leaves room for the influence zones.
        self.register_buffer("kernel_points", kernel_layout(kernel_size) * (kernel_extent * radius))
        self.weights = nn.Parameter(torch.empty(kernel_size, in_dim, out_dim))
        nn.init.kaiming_uniform_(self.weights.view(kernel_size * in_dim, out_dim).T, a=math.sqrt(5))

    def influence(self, q_points: Tensor, s_points: Tensor, neighbors: Tensor) -> Tensor:
        """(M, H, K) linear influence of every neighbour on every kernel point. Convolutions with the
        same neighbourhood, radius and sigma share it (the kernel layout is fixed), so callers may
        compute it once and pass it to each.

        Without autograd the result is a transposed view of an (M, K, H) contiguous tensor: the
        layout the per-point (K, H) @ (H, C) products of `forward` run fastest on."""
        rel = gather_padded(s_points, neighbors, _FAR) - q_points[:, None, :]  # (M, H, 3)
        kp = self.kernel_points
        # |rel - kp|^2 expanded, so no (M, H, K, 3) tensor is materialised.
        if torch.is_grad_enabled() and (rel.requires_grad or kp.requires_grad):
            d2 = (rel * rel).sum(-1, keepdim=True) - 2.0 * rel @ kp.T + (kp * kp).sum(-1)
            return torch.clamp(1.0 - torch.sqrt(torch.clamp(d2, min=1e-12)) / self.sigma, min=0.0)
        # Without autograd the same arithmetic in place, |kp|^2 added inside the product, and the
        # transposition folded into the last pass.
        m, h = neighbors.shape
        d2 = torch.addmm((kp * kp).sum(-1), rel.view(m * h, 3), kp.T, alpha=-2.0).view(m, h, len(kp))
        d2.add_((rel * rel).sum(-1, keepdim=True)).clamp_(min=1e-12).sqrt_()
        out = torch.empty((m, len(kp), h), dtype=d2.dtype, device=d2.device)
        torch.mul(d2.transpose(1, 2), -1.0 / self.sigma, out=out).add_(1.0).clamp_(min=0.0)
        return out.transpose(1, 2)

    def forward(self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbors: Tensor,
                influence: Tensor | None = None) -> Tensor:
        m, k = len(q_points), len(self.kernel_points)
        if influence is None:
            influence = self.influence(q_points, s_points, neighbors)
        nf = gather_padded(s_feats, neighbors)  # (M, H, C)
        weighted = torch.matmul(influence.transpose(1, 2), nf)  # (M, K, C)
        out = weighted.reshape(m, k * self.in_dim) @ self.weights.reshape(k * self.in_dim, self.out_dim)
        count = (neighbors < len(s_points)).sum(1, keepdim=True).clamp(min=1)
        return out / count

    def extra_repr(self) -> str:
        return f"{self.in_dim}, {self.out_dim}, radius={self.radius:g}, sigma={self.sigma:g}"


class GroupNorm(nn.Module):
    """GroupNorm over (N, C) point features of one cloud; groups = gcd(groups, C) so any width works."""

    def __init__(self, groups: int, channels: int):
        super().__init__()
        self.norm = nn.GroupNorm(math.gcd(groups, channels), channels)

    def forward(self, x: Tensor) -> Tensor:
        if len(x) * (x.shape[1] // self.norm.num_groups) <= 1:
            # one value per group (a one-point cloud): its normalised value is 0, leaving the bias
            return self.norm.bias.expand_as(x) + 0.0 * x
        return self.norm(x.T.unsqueeze(0)).squeeze(0).T


class UnaryBlock(nn.Module):
    """Linear + GroupNorm (+ LeakyReLU)."""

    def __init__(self, in_dim: int, out_dim: int, groups: int = 32, activation: bool = True):
        super().__init__()
        self.linear = nn.Linear(in_dim, out_dim, bias=False)
        self.norm = GroupNorm(groups, out_dim)
        self.act = nn.LeakyReLU(0.1) if activation else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.norm(self.linear(x)))


class ConvBlock(nn.Module):
    """KPConv + GroupNorm + LeakyReLU."""

    def __init__(self, in_dim: int, out_dim: int, radius: float, sigma: float, groups: int = 32):
        super().__init__()
        self.conv = KPConv(in_dim, out_dim, radius, sigma)
        self.norm = GroupNorm(groups, out_dim)
        self.act = nn.LeakyReLU(0.1)

    def forward(self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbors: Tensor,
                influence: Tensor | None = None) -> Tensor:
        return self.act(self.norm(self.conv(q_points, s_points, s_feats, neighbors, influence)))


class ResidualBlock(nn.Module):
    """Bottleneck: unary (C/4) -> KPConv -> unary (C), plus a shortcut (max-pooled when strided)."""

    def __init__(self, in_dim: int, out_dim: int, radius: float, sigma: float, groups: int = 32,
                 strided: bool = False):
        super().__init__()
        mid = max(out_dim // 4, 1)
        self.strided = strided
        self.unary1 = UnaryBlock(in_dim, mid, groups) if in_dim != mid else nn.Identity()
        self.conv = ConvBlock(mid, mid, radius, sigma, groups)
        self.unary2 = UnaryBlock(mid, out_dim, groups, activation=False)
        self.shortcut = UnaryBlock(in_dim, out_dim, groups, activation=False) if in_dim != out_dim else nn.Identity()
        self.act = nn.LeakyReLU(0.1)

    def influence(self, q_points: Tensor, s_points: Tensor, neighbors: Tensor) -> Tensor:
        return self.conv.conv.influence(q_points, s_points, neighbors)

    def forward(self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbors: Tensor,
                influence: Tensor | None = None) -> Tensor:
        x = self.unary2(self.conv(q_points, s_points, self.unary1(s_feats), neighbors, influence))
        shortcut = max_pool(s_feats, neighbors) if self.strided else s_feats
        return self.act(x + self.shortcut(shortcut))
