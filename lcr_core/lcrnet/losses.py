"""LCR-Net training losses. Each is 0 (or its minimum) on ground truth and grows with perturbation.

Convention: T_ab (4, 4) takes cloud a into cloud b's frame (b ~ T_ab a).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from lcr_core.lcrnet.targets import dense_match_targets, nearest, sparse_match_targets, transform

Tensor = torch.Tensor


def _nearest_distance(query: Tensor, support: Tensor) -> Tensor:
    """Differentiable distance of each query to its nearest support point: the neighbour is found
    without gradient, the distance to it is then recomputed with one."""
    _, idx = nearest(query, support)
    diff = query - support[idx.to(query.device)]
    # The clamp keeps the gradient finite at zero distance (a vote exactly on a point).
    return (diff * diff).sum(-1).clamp_min(1e-12).sqrt()


def keypoint_losses(votes_a: Tensor, votes_b: Tensor, points_a: Tensor, points_b: Tensor, T_ab: Tensor,
                    mask_a: Tensor | None = None, mask_b: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """(L_s1, L_s2) of the VoteEncoder.

    L_s1: symmetric chamfer distance between the voted keypoints of a (moved by T_ab) and of b; masks
    (bool per vote) restrict it to votes in the overlap region. L_s2: mean distance of each cloud's
    votes to its nearest measured point, averaged over the two clouds."""
    va = transform(T_ab, votes_a)
    sel_a = va if mask_a is None else va[mask_a]
    sel_b = votes_b if mask_b is None else votes_b[mask_b]
    if len(sel_a) == 0 or len(sel_b) == 0:
        l1 = (votes_a.sum() + votes_b.sum()) * 0.0
    else:
        l1 = _nearest_distance(sel_a, sel_b).mean() + _nearest_distance(sel_b, sel_a).mean()
    l2 = 0.5 * (_nearest_distance(votes_a, points_a).mean() + _nearest_distance(votes_b, points_b).mean())
    return l1, l2


def boundary_penalty(thetas: list[Tensor]) -> Tensor:
    """mean(max(|theta| - pi, 0)) over every angle of every tensor: keeps rotary angles in (-pi, pi]."""
    if not thetas:
        return torch.zeros(())
    flat = torch.cat([t.reshape(-1) for t in thetas])
    return F.relu(flat.abs() - math.pi).mean() if flat.numel() else flat.sum()


def triplet_loss(anchor: Tensor, positives: Tensor, negatives: Tensor, margin: float = 0.5) -> Tensor:
    """Lazy triplet on global descriptors: max(0, margin + d(a, hardest positive) - d(a, hardest
    negative)) with d the squared Euclidean distance.

    anchor (G,), positives (P, G), negatives (N, G); or batched: anchor (B, G), positives (B, P, G) or
    (B, G) (one each), negatives (B, N, G) or (B, G), averaged over the batch."""
    if anchor.dim() == 1:
        anchor, positives, negatives = anchor[None], positives[None], negatives[None]
    if positives.dim() == 2:
        positives = positives[:, None]
    if negatives.dim() == 2:
        negatives = negatives[:, None]
    d_pos, d_neg = hardest_distances(anchor, positives, negatives)
    return F.relu(margin + d_pos - d_neg).mean()


def hardest_distances(anchor: Tensor, positives: Tensor, negatives: Tensor, positive: str = "hardest"
                      ) -> tuple[Tensor, Tensor]:
    """(B,) squared distances of each anchor (B, G) to its farthest positive of (B, P, G) ("nearest":
    its closest) and to its nearest negative of (B, N, G)."""
    to_pos = ((positives - anchor[:, None]) ** 2).sum(-1)
    d_pos = to_pos.amax(1) if positive == "hardest" else to_pos.amin(1)
    d_neg = ((negatives - anchor[:, None]) ** 2).sum(-1).amin(1)
    return d_pos, d_neg


def batch_triplet_loss(anchor: Tensor, positives: Tensor, negatives: Tensor, margin: float = 0.5,
                       positive: str = "hardest") -> Tensor:
    """The lazy triplet across a batch: mean over anchor pairs (b, c) of max(0, margin + d(a_b, hardest
    positive of b) - d(a_c, hardest negative of c)). Retrieval thresholds one top-1 distance for all
    queries, so a revisit must be closer than an unrelated place for every query, not only for its
    own anchor; the diagonal (b = c) is the lazy triplet itself. positive="nearest" takes each
    anchor's closest positive instead, the one a top-1 retrieval returns.

    anchor (B, G), positives (B, P, G), negatives (B, N, G)."""
    if positive not in ("hardest", "nearest"):
        raise ValueError(f"batch_triplet_loss: positive={positive!r}; choices: hardest, nearest")
    d_pos, d_neg = hardest_distances(anchor, positives, negatives, positive)
    return F.relu(margin + d_pos[:, None] - d_neg[None, :]).mean()


def _gap_rows(log_assignment: Tensor, pos: Tensor, neg: Tensor, gamma: float) -> Tensor:
    """Row-wise gap loss over the real rows of (B, M+1, N+1) with positive / negative masks.

    For row i: g_ij = L_ij - mean_{pos} L + gamma over its negatives j, loss_i = log(1 + sum_j relu(g_ij)):
    zero once every negative sits `gamma` below the mean positive log-assignment."""
    L = log_assignment[:, :-1, :]
    pos, neg = pos[:, :-1, :], neg[:, :-1, :]
    n_pos = pos.sum(2)
    rows = n_pos > 0
    zero = torch.zeros((), dtype=L.dtype, device=L.device)
    mean_pos = torch.where(pos, L, zero).sum(2) / n_pos.clamp_min(1).to(L.dtype)
    gaps = torch.where(neg, F.relu(torch.where(neg, L, zero) - mean_pos[:, :, None] + gamma), zero)
    per_row = torch.log1p(gaps.sum(2))
    if not bool(rows.any()):
        return log_assignment.sum() * 0.0
    return per_row[rows].mean()


def gap_loss(log_assignment: Tensor, pos: Tensor, neg: Tensor, gamma: float = 0.5) -> Tensor:
    """The gap loss in both directions (rows, then columns), averaged; masks from `targets`."""
    rows = _gap_rows(log_assignment, pos, neg, gamma)
    cols = _gap_rows(log_assignment.transpose(1, 2), pos.transpose(1, 2), neg.transpose(1, 2), gamma)
    return 0.5 * (rows + cols)


def sparse_gap_loss(log_assignment: Tensor, overlap_targets: Tensor, gamma: float = 0.5,
                    positive_overlap: float = 0.1) -> Tensor:
    """Gap loss of the node assignment (Na+1, Nb+1): patch pairs with overlap > `positive_overlap`
    are positives, pairs with no overlap negatives; nodes without a positive belong to the dustbin."""
    pos, neg = sparse_match_targets(overlap_targets, positive_overlap)
    return gap_loss(log_assignment[None], pos, neg, gamma)


def dense_gap_loss(dense_log_assignment: Tensor, patch_points_a: Tensor, patch_points_b: Tensor,
                   masks: tuple[Tensor, Tensor] | list[Tensor], T_ab: Tensor, positive: float = 0.45,
                   negative: float = 0.9, gamma: float = 0.5) -> Tensor:
    """Gap loss of the dense assignments (K, P+1, P+1) of K patch pairs.

    masks = (masks_a, masks_b), each (K, P) True for real patch points. Point pairs closer than
    `positive` under T_ab are positives, farther than `negative` negatives."""
    if dense_log_assignment.shape[0] == 0:
        return dense_log_assignment.sum() * 0.0
    masks_a, masks_b = masks
    pos, neg = dense_match_targets(patch_points_a, patch_points_b, masks_a, masks_b, T_ab, positive, negative)
    return gap_loss(dense_log_assignment, pos, neg, gamma)


def node_overlap_bce(pred_logits: Tensor, targets: Tensor) -> Tensor:
    """Class-balanced binary cross-entropy on logits of node overlap (targets in [0, 1]): positives
    and negatives each carry half of the weight, so a small overlap region is not drowned out."""
    t = targets.to(pred_logits.dtype)
    pos = t >= 0.5
    n_pos = int(pos.sum())
    n_neg = t.numel() - n_pos
    if n_pos == 0 or n_neg == 0:
        w = torch.ones_like(t)
    else:
        w = torch.where(pos, 0.5 * t.numel() / n_pos, 0.5 * t.numel() / n_neg).to(t.dtype)
    return F.binary_cross_entropy_with_logits(pred_logits, t, weight=w)


__all__ = [
    "keypoint_losses", "boundary_penalty", "triplet_loss", "batch_triplet_loss", "gap_loss", "sparse_gap_loss",
    "dense_gap_loss",
    "node_overlap_bce",
]
