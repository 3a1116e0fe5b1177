"""KPEncoder (4 KPConv stages, 0.3 -> 2.4 m) and KPDecoder (nearest upsampling + skips back to 0.3 m)."""

from __future__ import annotations

import torch
from torch import nn

from lcr_core.lcrnet.preprocess import Pyramid, level_voxel_sizes
from lcr_core.nn.kpconv import ConvBlock, ResidualBlock, UnaryBlock

Tensor = torch.Tensor


class KPEncoder(nn.Module):
    """Stage l runs at pyramid level l; stages 2-4 open with a strided block (level l-1 -> l)."""

    def __init__(self, in_dim: int = 1, widths: list[int] = (128, 256, 512, 1024), voxel_size: float = 0.3,
                 radius_factor: float = 4.25, sigma_factor: float = 2.0, groups: int = 32):
        super().__init__()
        widths = list(widths)
        self.widths = widths
        voxels = level_voxel_sizes(voxel_size, len(widths))
        r = [v * radius_factor for v in voxels]
        s = [v * sigma_factor for v in voxels]
        init = max(widths[0] // 2, 1)
        self.stage1 = nn.ModuleList([ConvBlock(in_dim, init, r[0], s[0], groups),
                                     ResidualBlock(init, widths[0], r[0], s[0], groups)])
        self.stages = nn.ModuleList()
        for level in range(1, len(widths)):
            prev, w = widths[level - 1], widths[level]
            self.stages.append(nn.ModuleList([
                ResidualBlock(prev, prev, r[level - 1], s[level - 1], groups, strided=True),
                ResidualBlock(prev, w, r[level], s[level], groups),
                ResidualBlock(w, w, r[level], s[level], groups),
            ]))

    def forward(self, pyramid: Pyramid, features: Tensor | None = None) -> list[Tensor]:
        """Features of every stage: [(N_0, w_0), ..., (N_3, w_3)]."""
        p, nb = pyramid.points, pyramid.neighbors
        x = pyramid.features if features is None else features
        # Blocks on one neighbourhood share its kernel influence (computed once, the costly part).
        infl = self.stage1[0].conv.prepare(p[0], p[0], nb[0])
        for block in self.stage1:
            x = block(p[0], p[0], x, nb[0], infl)
        out = [x]
        for level, (strided, *blocks) in enumerate(self.stages, start=1):
            x = strided(p[level], p[level - 1], x, pyramid.subsampling[level - 1])
            infl = blocks[0].prepare(p[level], p[level], nb[level])
            for block in blocks:
                x = block(p[level], p[level], x, nb[level], infl)
            out.append(x)
        return out


class KPDecoder(nn.Module):
    """Upsample the coarsest features level by level (nearest), concatenate the encoder skip, unary."""

    def __init__(self, widths: list[int] = (128, 256, 512, 1024), out_dim: int = 128, groups: int = 32):
        super().__init__()
        widths = list(widths)
        self.blocks = nn.ModuleList()
        for level in range(len(widths) - 2, 0, -1):
            self.blocks.append(UnaryBlock(widths[level + 1] + widths[level], widths[level], groups))
        self.last = nn.Linear(widths[1] + widths[0], out_dim)

    def forward(self, pyramid: Pyramid, encoder_features: list[Tensor]) -> Tensor:
        x = encoder_features[-1]
        top = len(encoder_features) - 1
        upsampling = pyramid.upsampling_indices()
        for i, level in enumerate(range(top - 1, -1, -1)):
            x = torch.cat([x.index_select(0, upsampling[level]), encoder_features[level]], 1)
            x = self.blocks[i](x) if level > 0 else self.last(x)
        return x
