"""Each loss is zero (or minimal) on ground truth and grows with perturbation; gradients flow."""

from __future__ import annotations

import math

import pytest
import torch

from lcr_core.lcrnet.losses import (
    batch_triplet_loss,
    boundary_penalty,
    dense_gap_loss,
    keypoint_losses,
    node_overlap_bce,
    sparse_gap_loss,
    triplet_loss,
)
from lcr_core.lcrnet.targets import dense_match_targets, sparse_match_targets
from lcr_core.nn.sinkhorn import log_sinkhorn


def _T(yaw=0.5, t=(1.0, 2.0, 0.0)):
    T = torch.eye(4)
    T[:2, :2] = torch.tensor([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    T[:3, 3] = torch.tensor(t)
    return T


def _apply(T, p):
    return p @ T[:3, :3].T + T[:3, 3]


def test_keypoint_losses_zero_on_ground_truth_and_growing():
    g = torch.Generator().manual_seed(0)
    T = _T()
    pts_a = torch.rand(500, 3, generator=g) * 10
    pts_b = _apply(T, pts_a)
    votes_a = pts_a[:80].clone().requires_grad_(True)
    votes_b = _apply(T, pts_a[:80]).detach()
    l1, l2 = keypoint_losses(votes_a, votes_b, pts_a, pts_b, T)
    assert l1.item() < 1e-4 and l2.item() < 1e-4
    (l1 + l2).backward()
    assert torch.isfinite(votes_a.grad).all()
    noise = torch.randn(80, 3, generator=g)
    prev = (l1.item(), l2.item())
    for s in (0.05, 0.2, 0.8):
        p1, p2 = keypoint_losses(pts_a[:80] + s * noise, votes_b, pts_a, pts_b, T)
        assert p1.item() > prev[0] and p2.item() > prev[1]
        prev = (p1.item(), p2.item())
    # a wrong pose hurts the chamfer term only
    w1, w2 = keypoint_losses(pts_a[:80], votes_b, pts_a, pts_b, _T(0.9))
    assert w1.item() > 0.5 and w2.item() < 1e-4


def test_keypoint_loss_gradient_moves_votes_onto_points():
    g = torch.Generator().manual_seed(1)
    pts = torch.rand(300, 3, generator=g) * 5
    votes = (pts[:40] + 0.3 * torch.randn(40, 3, generator=g)).requires_grad_(True)
    opt = torch.optim.SGD([votes], lr=8.0)  # the mean spreads the gradient over 2 x 40 votes
    first = None
    for _ in range(30):
        opt.zero_grad()
        _, l2 = keypoint_losses(votes, pts[:40], pts, pts, torch.eye(4))
        first = l2.item() if first is None else first
        l2.backward()
        opt.step()
    assert l2.item() < 0.5 * first


def test_boundary_penalty():
    inside = [torch.tensor([0.0, 3.0, -3.1]), torch.tensor([[math.pi, -math.pi]])]
    assert boundary_penalty(inside).item() == 0.0
    a = boundary_penalty([torch.tensor([4.0, 0.0])]).item()
    b = boundary_penalty([torch.tensor([5.0, 0.0])]).item()
    assert a == pytest.approx((4.0 - math.pi) / 2) and b > a
    assert boundary_penalty([]).item() == 0.0


def test_triplet_loss():
    g = torch.Generator().manual_seed(2)
    anchor = torch.nn.functional.normalize(torch.randn(16, generator=g), dim=0)
    pos = anchor + 0.01 * torch.randn(3, 16, generator=g)
    neg = -anchor + 0.01 * torch.randn(5, 16, generator=g)
    assert triplet_loss(anchor, pos, neg, margin=0.5).item() == 0.0
    prev = 0.0
    for t in (0.7, 0.85, 1.0):  # one negative slides towards the anchor
        neg2 = neg.clone()
        neg2[2] = (1 - t) * neg[2] + t * anchor
        cur = triplet_loss(anchor, pos, neg2, margin=0.5).item()
        assert cur > prev
        prev = cur
    # batched form: (B, G) anchors, one positive each, (B, N, G) negatives
    batched = triplet_loss(torch.stack([anchor, anchor]), torch.stack([pos[0], pos[0]]),
                           torch.stack([neg, neg2]), margin=0.5)
    single = triplet_loss(anchor, pos[:1], neg2, margin=0.5)
    assert batched.item() == pytest.approx(single.item() / 2, rel=1e-5)


def test_batch_triplet_compares_each_positive_with_every_anchors_negative():
    g = torch.Generator().manual_seed(4)
    unit = lambda *shape: torch.nn.functional.normalize(torch.randn(*shape, generator=g), dim=-1)  # noqa: E731
    anchor = unit(3, 16)
    pos = anchor[:, None] + 0.01 * unit(3, 2, 16)
    neg = -anchor[:, None] + 0.01 * unit(3, 4, 16)
    assert batch_triplet_loss(anchor, pos, neg).item() == 0.0
    # one positive of anchor 0 as far as the negatives (d ~ 4): its own triplet and every cross pair see it
    far = pos.clone()
    far[0, 1] = -anchor[0]
    d_pos = ((far - anchor[:, None]) ** 2).sum(-1).amax(1)
    d_neg = ((neg - anchor[:, None]) ** 2).sum(-1).amin(1)
    expected = torch.relu(0.5 + d_pos[:, None] - d_neg[None]).mean()
    assert expected.item() > 0.0
    assert batch_triplet_loss(anchor, far, neg).item() == pytest.approx(expected.item(), rel=1e-6)
    # a negative close to its own anchor is penalised against every anchor's positive, not only
    # its own anchor's (the lazy triplet's one row)
    close = neg.clone()
    close[2, 0] = anchor[2] + 0.3 * unit(16)
    d_close = ((close - anchor[:, None]) ** 2).sum(-1).amin(1)
    per_pair = torch.relu(0.5 + ((pos - anchor[:, None]) ** 2).sum(-1).amax(1)[:, None] - d_close[None])
    assert (per_pair[:, 2] > 0).all() and per_pair[:, :2].sum() == 0
    assert batch_triplet_loss(anchor, pos, close).item() == pytest.approx(per_pair.mean().item(), rel=1e-6)
    # positive="nearest": anchor 0's far positive no longer counts, its near one does
    assert batch_triplet_loss(anchor, far, neg, positive="nearest").item() == 0.0
    assert batch_triplet_loss(anchor, far, neg).item() > 0.0
    with pytest.raises(ValueError, match="positive='easiest'"):
        batch_triplet_loss(anchor, pos, neg, positive="easiest")


def _overlaps(seed=3, na=12, nb=10):
    g = torch.Generator().manual_seed(seed)
    ov = torch.zeros(na, nb)
    for i in range(8):  # a few true pairs, some rows/cols without a partner
        ov[i, i] = 0.5 + 0.4 * torch.rand(1, generator=g).item()
    ov[0, 1] = 0.05  # ambiguous: neither positive nor negative
    return ov


def test_sparse_gap_loss_zero_on_ground_truth_and_growing():
    ov = _overlaps()
    pos, _ = sparse_match_targets(ov)
    gt = torch.where(pos[0], torch.tensor(0.0), torch.tensor(-20.0))
    assert sparse_gap_loss(gt, ov).item() == 0.0
    g = torch.Generator().manual_seed(4)
    noise = torch.rand(gt.shape, generator=g) * 40
    prev = 0.0
    for s in (0.5, 0.75, 1.0):
        cur = sparse_gap_loss(gt + s * noise * (~pos[0]).float(), ov).item()
        assert cur > prev
        prev = cur


def test_sparse_gap_loss_trains_scores_and_dustbin_through_sinkhorn():
    ov = _overlaps()
    g = torch.Generator().manual_seed(5)
    scores = (torch.randn(12, 10, generator=g)).requires_grad_(True)
    dustbin = torch.tensor(1.0, requires_grad=True)
    opt = torch.optim.Adam([scores, dustbin], lr=0.2)
    losses = []
    for _ in range(40):
        opt.zero_grad()
        loss = sparse_gap_loss(log_sinkhorn(scores[None], dustbin, 20)[0], ov)
        loss.backward()
        assert dustbin.grad is not None and torch.isfinite(dustbin.grad)
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0]
    assert dustbin.item() != 1.0


def _dense_case(seed=6):
    g = torch.Generator().manual_seed(seed)
    T = _T(0.3)
    a = torch.rand(3, 8, 3, generator=g) * 6
    b = _apply(T, a.reshape(-1, 3)).reshape(3, 8, 3)
    b = b[:, torch.randperm(8, generator=g)]
    b[:, :2] += 40.0  # unmatched points
    ma = torch.ones(3, 8, dtype=torch.bool)
    mb = torch.ones(3, 8, dtype=torch.bool)
    ma[2, 6:] = False
    mb[1, 7] = False
    return a, b, ma, mb, T


def test_dense_gap_loss_zero_on_ground_truth_and_growing():
    a, b, ma, mb, T = _dense_case()
    pos, neg = dense_match_targets(a, b, ma, mb, T)
    valid = torch.cat([ma, torch.ones(3, 1, dtype=torch.bool)], 1)[:, :, None] & \
        torch.cat([mb, torch.ones(3, 1, dtype=torch.bool)], 1)[:, None, :]
    gt = torch.where(pos, 0.0, -20.0).masked_fill(~valid, float("-inf"))
    assert dense_gap_loss(gt, a, b, (ma, mb), T).item() == 0.0
    g = torch.Generator().manual_seed(7)
    noise = torch.rand(gt.shape, generator=g) * 40
    prev = 0.0
    for s in (0.5, 0.75, 1.0):
        cur = dense_gap_loss(gt + s * noise * neg.float(), a, b, (ma, mb), T).item()
        assert cur > prev
        prev = cur
    # and through Sinkhorn with padding: gradients reach the dustbin, stay finite
    scores = torch.randn(3, 8, 8, generator=g).requires_grad_(True)
    dustbin = torch.tensor(1.0, requires_grad=True)
    loss = dense_gap_loss(log_sinkhorn(scores, dustbin, 20, ma, mb), a, b, (ma, mb), T)
    loss.backward()
    assert torch.isfinite(dustbin.grad) and dustbin.grad.abs() > 0
    assert torch.isfinite(scores.grad).all()
    assert dense_gap_loss(gt[:0], a[:0], b[:0], (ma[:0], mb[:0]), T).item() == 0.0


def test_node_overlap_bce_minimal_on_ground_truth():
    t = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    sure = node_overlap_bce(20 * (2 * t - 1), t).item()
    assert sure < 1e-6
    prev = sure
    for flips in (1, 2, 4):
        logits = 20 * (2 * t - 1)
        logits[:flips] = -logits[:flips]
        cur = node_overlap_bce(logits, t).item()
        assert cur > prev
        prev = cur
    # class balance: missing the rare positive costs as much as missing all negatives together
    miss_pos = node_overlap_bce(torch.where(t > 0, -5.0, -5.0), t).item()
    miss_neg = node_overlap_bce(torch.where(t > 0, 5.0, 5.0), t).item()
    assert miss_pos == pytest.approx(miss_neg, rel=1e-5)
