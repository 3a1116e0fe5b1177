"""Rigid kernel point convolution (KPConv) with linear influence, and the residual blocks built on it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from lcr_core.nn import kpconv_kernels as kernels
from lcr_core.nn.ops import gather_padded, max_pool

Tensor = torch.Tensor

# Shadow neighbours sit this far away, so their influence on every kernel point is exactly zero.
_FAR = 1.0e6
_NO_RESIDUAL = np.zeros((0, 0), dtype=np.float32)  # the compiled GroupNorm's "no residual"


@dataclass
class Influence:
    """A neighbourhood's kernel influence from the compiled kernels: its non-zero entries per query
    (row pointers, support index, kernel point, weight), what the compiled aggregation reads.
    The dense form is computed only if asked for (`dense`, `kernel_major`: tests, the tensor fallback)."""

    sparse: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # row pointers (M + 1,), n, k, w
    shape: tuple[int, int]  # (M, H)
    inputs: tuple  # (q, s, neighbours, kernel points, sigma) as the kernels take them
    count: Tensor | None = None  # (M, 1) real neighbours per query (at least 1), float32: divided by as is
    _kernel_major: Tensor | None = None

    @property
    def kernel_major(self) -> Tensor:
        """(K, M * H), kernel-point-major."""
        if self._kernel_major is None:
            self._kernel_major = torch.from_numpy(kernels.influence(*self.inputs))
        return self._kernel_major

    @property
    def dense(self) -> Tensor:
        """(M, H, K), as `KPConv.influence` returns it."""
        return self.kernel_major.T.reshape(*self.shape, -1)


def _compiled(*tensors: Tensor) -> bool:
    """Whether the compiled kernels may run: Numba present, float32 CPU tensors, no autograd."""
    if not kernels.available():
        return False
    grad = torch.is_grad_enabled()
    return all(t.device.type == "cpu" and t.dtype == torch.float32 and not (grad and t.requires_grad)
               for t in tensors)


def _np(t: Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().numpy())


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

    def _weights_by_output(self) -> Tensor:
        """The weights as a contiguous (out, K * in) matrix, for inference: the GEMM torch picks for
        F.linear then runs narrow outputs (8, 16 channels) up to 2x faster than the (K * in, out)
        product, wide ones as fast. Kept while the weights are unchanged (same storage, version)."""
        w = self.weights
        key = (w.data_ptr(), w._version, w.device, w.dtype)
        cached = self.__dict__.get("_by_output")
        if cached is None or cached[0] != key:
            cached = (key, w.detach().reshape(-1, self.out_dim).T.contiguous())
            self.__dict__["_by_output"] = cached
        return cached[1]

    def influence(self, q_points: Tensor, s_points: Tensor, neighbors: Tensor) -> Tensor:
        """(M, H, K) linear influence of every neighbour on every kernel point. Convolutions with the
        same neighbourhood, radius and sigma share it (the kernel layout is fixed), so callers may
        compute it once and pass it to each (or `prepare` it: the same, plus its sparse form)."""
        kp = self.kernel_points
        if self._sparse(q_points, s_points):
            return self.prepare(q_points, s_points, neighbors).dense
        rel = gather_padded(s_points, neighbors, _FAR) - q_points[:, None, :]  # (M, H, 3)
        # |rel - kp|^2 expanded, so no (M, H, K, 3) tensor is materialised.
        if torch.is_grad_enabled() and (rel.requires_grad or kp.requires_grad):
            d2 = (rel * rel).sum(-1, keepdim=True) - 2.0 * rel @ kp.T + (kp * kp).sum(-1)
            return torch.clamp(1.0 - torch.sqrt(torch.clamp(d2, min=1e-12)) / self.sigma, min=0.0)
        # Without autograd the same arithmetic in place: half the memory traffic.
        d2 = torch.matmul(rel, kp.T).mul_(-2.0).add_((rel * rel).sum(-1, keepdim=True)).add_((kp * kp).sum(-1))
        return d2.clamp_(min=1e-12).sqrt_().mul_(-1.0 / self.sigma).add_(1.0).clamp_(min=0.0)

    def _sparse(self, q_points: Tensor, s_points: Tensor) -> bool:
        """Whether the compiled sparse influence runs (it takes up to 16 kernel points)."""
        return len(self.kernel_points) <= 16 and _compiled(q_points, s_points, self.kernel_points)

    def prepare(self, q_points: Tensor, s_points: Tensor, neighbors: Tensor) -> Tensor | Influence:
        """The influence to share between convolutions of one neighbourhood: with the compiled
        kernels an `Influence` (its non-zero entries, without the dense array), else the tensor."""
        if not self._sparse(q_points, s_points):
            return self.influence(q_points, s_points, neighbors)
        inputs = (_np(q_points), _np(s_points), _np(neighbors), _np(self.kernel_points), float(self.sigma))
        *sparse, real = kernels.sparse_influence(*inputs)
        return Influence(tuple(sparse), tuple(neighbors.shape), inputs, torch.from_numpy(real.astype(np.float32)))

    def forward(self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbors: Tensor,
                influence: Tensor | Influence | None = None) -> Tensor:
        m, k = len(q_points), len(self.kernel_points)
        if influence is None:
            influence = self.prepare(q_points, s_points, neighbors)
        if isinstance(influence, Influence) and _compiled(s_feats):
            weighted = torch.from_numpy(kernels.aggregate_sparse(*influence.sparse, _np(s_feats), k))
        else:
            dense = influence.dense if isinstance(influence, Influence) else influence
            if _compiled(s_feats, dense):
                weighted = torch.from_numpy(kernels.aggregate(_np(dense), _np(neighbors), _np(s_feats)))
            else:
                nf = gather_padded(s_feats, neighbors)  # (M, H, C)
                weighted = torch.matmul(dense.transpose(1, 2), nf)  # (M, K, C)
        if torch.is_grad_enabled() and self.weights.requires_grad:
            out = weighted.reshape(m, k * self.in_dim) @ self.weights.reshape(k * self.in_dim, self.out_dim)
        else:
            out = torch.nn.functional.linear(weighted.reshape(m, k * self.in_dim), self._weights_by_output())
        if isinstance(influence, Influence):
            if influence.count is None:  # shared by the convolutions of the neighbourhood
                influence.count = (neighbors < len(s_points)).sum(1, keepdim=True).clamp(min=1).float()
            return out.div_(influence.count) if not out.requires_grad else out / influence.count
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

    def fused(self, x: Tensor, act: nn.Module, residual: Tensor | None = None) -> Tensor:
        """act(self(x)) (act(self(x) + residual) with a residual) for act = LeakyReLU or Identity,
        in one compiled kernel when it may run."""
        norm = self.norm
        if norm.affine and len(x) * (x.shape[1] // norm.num_groups) > 1 and \
                isinstance(act, nn.LeakyReLU | nn.Identity) and _compiled(x, norm.weight, norm.bias) and \
                (residual is None or (residual.shape == x.shape and _compiled(residual))):
            leaky = isinstance(act, nn.LeakyReLU)
            return torch.from_numpy(kernels.group_norm(
                _np(x), norm.num_groups, _np(norm.weight), _np(norm.bias), float(norm.eps),
                float(act.negative_slope) if leaky else 0.0, leaky,
                _NO_RESIDUAL if residual is None else _np(residual)))
        return act(self(x)) if residual is None else act(self(x) + residual)


class UnaryBlock(nn.Module):
    """Linear + GroupNorm (+ LeakyReLU)."""

    def __init__(self, in_dim: int, out_dim: int, groups: int = 32, activation: bool = True):
        super().__init__()
        self.linear = nn.Linear(in_dim, out_dim, bias=False)
        self.norm = GroupNorm(groups, out_dim)
        self.act = nn.LeakyReLU(0.1) if activation else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return self.norm.fused(self.linear(x), self.act)

    def plus(self, x: Tensor, residual: Tensor, act: nn.Module) -> Tensor:
        """act(self(x) + residual), fused into the GroupNorm pass for a block without activation."""
        if isinstance(self.act, nn.Identity):
            return self.norm.fused(self.linear(x), act, residual)
        return act(self(x) + residual)


class ConvBlock(nn.Module):
    """KPConv + GroupNorm + LeakyReLU."""

    def __init__(self, in_dim: int, out_dim: int, radius: float, sigma: float, groups: int = 32):
        super().__init__()
        self.conv = KPConv(in_dim, out_dim, radius, sigma)
        self.norm = GroupNorm(groups, out_dim)
        self.act = nn.LeakyReLU(0.1)

    def forward(self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbors: Tensor,
                influence: Tensor | Influence | None = None) -> Tensor:
        return self.norm.fused(self.conv(q_points, s_points, s_feats, neighbors, influence), self.act)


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

    def _sparse(self, q_points: Tensor, s_points: Tensor) -> bool:
        """Whether the compiled sparse influence runs (it takes up to 16 kernel points)."""
        return len(self.kernel_points) <= 16 and _compiled(q_points, s_points, self.kernel_points)

    def prepare(self, q_points: Tensor, s_points: Tensor, neighbors: Tensor) -> Tensor | Influence:
        return self.conv.conv.prepare(q_points, s_points, neighbors)

    def forward(self, q_points: Tensor, s_points: Tensor, s_feats: Tensor, neighbors: Tensor,
                influence: Tensor | Influence | None = None) -> Tensor:
        x = self.conv(q_points, s_points, self.unary1(s_feats), neighbors, influence)
        shortcut = max_pool(s_feats, neighbors) if self.strided else s_feats
        return self.unary2.plus(x, self.shortcut(shortcut), self.act)
