"""LCR-Net's matching head: sparse (node) matching, then dense matching inside matched patches.

1. Sparse: scores <H_a, H_b> / sqrt(node_dim), Sinkhorn with a learnable dustbin (log domain when
   gradients are needed, the faster exp domain otherwise); node correspondences are mutual
   row/column maxima that beat the dustbin (or the top-k entries when `num_correspondences` is set).
2. Patches: every dense point joins its nearest node, at most `patch_size` per node, nearest first.
3. Dense: per matched patch pair, scores <F_a, F_b> / sqrt(dense_dim) and a Sinkhorn with its own
   dustbin; a point pair is a match when it is the row maximum or the column maximum and beats the
   dustbin (both kinds kept), scored by its assignment probability.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from lcr_core.lcrnet.targets import gather_patches, nearest
from lcr_core.nn.sinkhorn import sinkhorn

Tensor = torch.Tensor


def point_to_node_patches(points: Tensor, nodes: Tensor, patch_size: int) -> Tensor:
    """(N, patch_size) long indices into `points`, each point in the patch of its nearest node, at most
    `patch_size` per node, nearest first; padded with -1."""
    N = len(nodes)
    patches = torch.full((N, patch_size), -1, dtype=torch.long, device=points.device)
    if N == 0 or len(points) == 0:
        return patches
    dist, owner = nearest(points, nodes)
    dist, owner = dist.to(points.device), owner.to(points.device)
    by_dist = torch.argsort(dist, stable=True)
    order = by_dist[torch.sort(owner[by_dist], stable=True).indices]  # by node, then distance
    owner_sorted = owner[order]
    counts = torch.bincount(owner_sorted, minlength=N)
    starts = torch.cumsum(counts, 0) - counts
    rank = torch.arange(len(order), device=points.device) - starts[owner_sorted]
    keep = rank < patch_size
    patches[owner_sorted[keep], rank[keep]] = order[keep]
    return patches


def mutual_matches(log_assignment: Tensor) -> Tensor:
    """Boolean (M, N) (or (B, M, N)) of entries that are the maximum of their row and of their column
    over the dustbin-augmented matrix, i.e. mutual best matches that beat the dustbin."""
    L = log_assignment
    row_best = L.argmax(-1, keepdim=True)
    col_best = L.argmax(-2, keepdim=True)
    ar_c = torch.arange(L.shape[-1], device=L.device)
    ar_r = torch.arange(L.shape[-2], device=L.device)[:, None]
    row_max = row_best == ar_c
    col_max = col_best == ar_r
    return (row_max & col_max)[..., :-1, :-1]


def either_matches(log_assignment: Tensor) -> Tensor:
    """Boolean (..., M, N): row maxima or column maxima (over the augmented matrix) that beat the dustbin."""
    L = log_assignment
    ar_c = torch.arange(L.shape[-1], device=L.device)
    ar_r = torch.arange(L.shape[-2], device=L.device)[:, None]
    row_max = L.argmax(-1, keepdim=True) == ar_c
    col_max = L.argmax(-2, keepdim=True) == ar_r
    finite = torch.isfinite(L)
    return ((row_max | col_max) & finite)[..., :-1, :-1]


class DenseMatchingHead(nn.Module):
    """Sparse-to-dense matching head with one learnable dustbin per Sinkhorn (sparse, dense)."""

    def __init__(self, node_dim: int = 512, dense_dim: int = 128, iters: int = 100,
                 num_correspondences: int | None = None, patch_size: int = 128, dustbin_init: float = 1.0,
                 log_domain: bool | None = None, sinkhorn_checkpoint: int = 0) -> None:
        super().__init__()
        self.node_dim = node_dim
        self.dense_dim = dense_dim
        self.iters = iters
        self.num_correspondences = num_correspondences
        self.patch_size = patch_size
        # None: the exponential-domain solver when no gradient is needed (True forces the log domain).
        self.log_domain = log_domain
        # >0: gradient checkpointing every that many dense Sinkhorn iterations (training memory).
        self.sinkhorn_checkpoint = sinkhorn_checkpoint
        self.sparse_dustbin = nn.Parameter(torch.tensor(float(dustbin_init)))
        self.dense_dustbin = nn.Parameter(torch.tensor(float(dustbin_init)))

    def sparse_assignment(self, node_feats_a: Tensor, node_feats_b: Tensor) -> Tensor:
        scores = node_feats_a @ node_feats_b.T / math.sqrt(node_feats_a.shape[-1])
        return sinkhorn(scores[None], self.sparse_dustbin, self.iters, log_domain=self.log_domain)[0]

    def select_nodes(self, log_assignment: Tensor) -> tuple[Tensor, Tensor]:
        inner = log_assignment[:-1, :-1]
        if self.num_correspondences is not None:
            k = min(self.num_correspondences, inner.numel())
            vals, flat = inner.reshape(-1).topk(k)
            corr = torch.stack([flat // inner.shape[1], flat % inner.shape[1]], 1)
            return corr, vals.exp()
        corr = torch.nonzero(mutual_matches(log_assignment))
        return corr, inner[corr[:, 0], corr[:, 1]].exp()

    def dense_assignment(self, dense_a: Tensor, dense_b: Tensor, idx_a: Tensor, idx_b: Tensor, mask_a: Tensor,
                         mask_b: Tensor) -> Tensor:
        """(K, P+1, P+1) log-assignments of K patch pairs (point indices idx_* (K, P), -1 padded).

        Patches fill nearest first, so a patch's points are a prefix of its row: pairs are solved in
        buckets of the power-of-two width (>= 16) that holds both patches, and the results padded
        back to P. Most patches are far from full, and the cost grows with the width squared."""
        K, P = idx_a.shape
        scale = 1.0 / math.sqrt(dense_a.shape[-1])
        need = torch.maximum(mask_a.sum(1), mask_b.sum(1)).clamp_min(1)
        width = (2 ** torch.ceil(torch.log2(need.double()))).long().clamp_min(16).clamp_max(P)
        blocks, order = [], []
        for w in torch.unique(width).tolist():
            sel = torch.nonzero(width == w)[:, 0]
            fa = dense_a[idx_a[sel, :w].clamp_min(0)]
            fb = dense_b[idx_b[sel, :w].clamp_min(0)]
            scores = torch.einsum("kpd,kqd->kpq", fa, fb) * scale
            d = sinkhorn(scores, self.dense_dustbin, self.iters, mask_a[sel, :w], mask_b[sel, :w],
                         log_domain=self.log_domain, checkpoint_every=self.sinkhorn_checkpoint)
            if w < P:
                pad = d.new_full((len(sel), P + 1, P + 1), float("-inf"))
                pad = torch.cat([
                    torch.cat([d[:, :w, :w], pad[:, :w, w:P], d[:, :w, w:]], 2),
                    pad[:, w:P],
                    torch.cat([d[:, w:, :w], pad[:, :1, w:P], d[:, w:, w:]], 2),
                ], 1)
                d = pad
            blocks.append(d)
            order.append(sel)
        if not blocks:
            return dense_a.new_zeros((0, P + 1, P + 1))
        return torch.cat(blocks)[torch.argsort(torch.cat(order))]

    def forward(self, nodes_a: Tensor, node_feats_a: Tensor, nodes_b: Tensor, node_feats_b: Tensor,
                points_a: Tensor, dense_a: Tensor, points_b: Tensor, dense_b: Tensor,
                gt_node_corr: Tensor | None = None, patches_a: Tensor | None = None,
                patches_b: Tensor | None = None) -> dict[str, Tensor]:
        """See the module docstring. `gt_node_corr` (K, 2), when given, replaces the predicted node
        correspondences for the dense stage (training); precomputed patches may be passed in."""
        sparse = self.sparse_assignment(node_feats_a, node_feats_b)
        if gt_node_corr is not None:
            node_corr = gt_node_corr.long().to(sparse.device)
            node_scores = sparse[:-1, :-1][node_corr[:, 0], node_corr[:, 1]].exp()
        else:
            node_corr, node_scores = self.select_nodes(sparse)
        if patches_a is None:
            patches_a = point_to_node_patches(points_a, nodes_a, self.patch_size)
        if patches_b is None:
            patches_b = point_to_node_patches(points_b, nodes_b, self.patch_size)

        ia, ib = node_corr[:, 0], node_corr[:, 1]
        pts_a, mask_a = gather_patches(points_a, patches_a, ia)
        pts_b, mask_b = gather_patches(points_b, patches_b, ib)
        dense = self.dense_assignment(dense_a, dense_b, patches_a[ia], patches_b[ib], mask_a, mask_b)

        k, i, j = torch.nonzero(either_matches(dense), as_tuple=True)
        return {
            "sparse_log_assignment": sparse,
            "node_corr": node_corr,
            "node_corr_scores": node_scores,
            "patches_a": patches_a,
            "patches_b": patches_b,
            "dense_log_assignment": dense,
            "patch_points_a": pts_a,
            "patch_points_b": pts_b,
            "patch_masks_a": mask_a,
            "patch_masks_b": mask_b,
            "corr_a": pts_a[k, i],
            "corr_b": pts_b[k, j],
            "corr_scores": dense[k, i, j].exp(),
            "corr_patch": k,
            "corr_index_a": patches_a[ia[k], i],  # each dense pair's point in points_a
            "corr_index_b": patches_b[ib[k], j],  # and in points_b
        }


__all__ = ["DenseMatchingHead", "point_to_node_patches", "mutual_matches", "either_matches"]
