"""Rigid pose solvers over point correspondences (torch in, torch out, any device).

Convention: a correspondence is (a_i, b_i) and every solver returns the 4x4 T with b_i ~ T a_i
(a = source, b = target), i.e. the transform that takes the a-cloud into the b-cloud's frame.
"""

from __future__ import annotations

import torch

from lcr_core import se3

Tensor = torch.Tensor


def _proper_rotation(H: Tensor) -> Tensor:
    """(B, 3, 3) rotations best aligning cross-covariances H = sum w (a - ca)(b - cb)^T: the sign of the
    last singular direction is chosen so that the result is a rotation, never a reflection."""
    U, _, Vh = torch.linalg.svd(H)
    V = Vh.transpose(1, 2)
    d = torch.sign(torch.linalg.det(V @ U.transpose(1, 2)))
    d = torch.where(d == 0, torch.ones_like(d), d)
    return V @ torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], 1)) @ U.transpose(1, 2)


def weighted_kabsch(src: Tensor, tgt: Tensor, weights: Tensor | None = None, eps: float = 1e-8) -> Tensor:
    """Weighted least-squares rigid transform, batched: src, tgt (B, N, 3), weights (B, N) -> (B, 4, 4).

    Unbatched (N, 3) inputs give a (4, 4). The 3x3 SVD runs in float64 (it is tiny) and the sign of
    the last singular direction is chosen so that the result is a rotation, never a reflection (which
    also makes planar point sets solvable). An all-zero weight row yields the identity."""
    unbatched = src.dim() == 2
    if unbatched:
        src, tgt = src[None], tgt[None]
        weights = None if weights is None else weights[None]
    B, N, _ = src.shape
    if weights is None:
        weights = src.new_ones(B, N)
    w = weights.to(src.dtype).clamp_min(0)
    total = w.sum(1, keepdim=True)
    empty = total[:, 0] <= eps
    w = w / total.clamp_min(eps)
    c_src = (w[:, :, None] * src).sum(1)
    c_tgt = (w[:, :, None] * tgt).sum(1)
    H = torch.bmm((w[:, :, None] * (src - c_src[:, None])).transpose(1, 2), tgt - c_tgt[:, None]).double()
    R = _proper_rotation(H).to(src.dtype)
    t = c_tgt - (R @ c_src[:, :, None])[:, :, 0]
    T = torch.eye(4, dtype=src.dtype, device=src.device).repeat(B, 1, 1)
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    if bool(empty.any()):
        T = torch.where(empty[:, None, None], torch.eye(4, dtype=src.dtype, device=src.device), T)
    return T[0] if unbatched else T


def apply(T: Tensor, points: Tensor) -> Tensor:
    """T (4, 4) or (H, 4, 4) applied to points (N, 3) or (H, N, 3)."""
    # addmm / baddbmm: a plain `points @ R.T + t` takes a slow path for (N, 3) x (3, 3) (~15x here).
    R, t = T[..., :3, :3], T[..., :3, 3]
    if T.dim() == 2 and points.dim() == 2:
        return torch.addmm(t, points, R.T)
    if T.dim() == 3:
        pts = points.expand(T.shape[0], -1, -1) if points.dim() == 2 else points
        return torch.baddbmm(t[:, None, :], pts, R.transpose(1, 2))
    return points @ R.transpose(-1, -2) + t[..., None, :]


def residuals(corr_a: Tensor, corr_b: Tensor, T: Tensor) -> Tensor:
    """|T a - b| per correspondence: T (4, 4) -> (C,), or T (H, 4, 4) -> (H, C)."""
    return torch.linalg.vector_norm(apply(T, corr_a) - corr_b, dim=-1)


def inlier_mask(corr_a: Tensor, corr_b: Tensor, T: Tensor, threshold: float) -> Tensor:
    """Correspondences within `threshold` (metres) of each other under T."""
    return residuals(corr_a, corr_b, T) < threshold


def _count_inliers(corr_a: Tensor, corr_b: Tensor, transforms: Tensor, threshold: float,
                   chunk_elems: int = 1 << 20) -> Tensor:
    """Inlier counts (H,) of H hypotheses over all C correspondences.

    |R a + t - b|^2 = |a|^2 + |b|^2 + f(a, b) . g(R, t) with f = [vec(b a^T), a, b, 1] and
    g = [-2 vec(R), 2 R^T t, -2 t, |t|^2], so scoring a chunk of hypotheses is one (C, 16) x (16, h)
    matrix product and a comparison, instead of materialising (h, C, 3) residuals. Both clouds are
    centred first to keep the expansion's cancellation error far below the threshold."""
    C = corr_a.shape[0]
    ca, cb = corr_a.mean(0), corr_b.mean(0)
    a, b = corr_a - ca, corr_b - cb
    R = transforms[:, :3, :3]
    t = (R @ ca) + transforms[:, :3, 3] - cb
    f = torch.cat([(b[:, :, None] * a[:, None, :]).reshape(C, 9), a, b, a.new_ones(C, 1)], 1)
    g = torch.cat([-2 * R.reshape(-1, 9), 2 * (R.transpose(1, 2) @ t[:, :, None])[:, :, 0], -2 * t,
                   (t * t).sum(1, keepdim=True)], 1).T.contiguous()
    rhs = (threshold * threshold - (a * a).sum(1) - (b * b).sum(1))[:, None]
    # Chunks keep the (C, h) block in cache on a CPU; a GPU takes far larger ones.
    budget = chunk_elems if corr_a.device.type == "cpu" else 1 << 27
    step = max(1, budget // max(C, 1))
    counts = [(f @ g[:, s:s + step] < rhs).sum(0) for s in range(0, g.shape[1], step)]
    return torch.cat(counts) if counts else transforms.new_zeros(0, dtype=torch.long)


def _group_by(labels: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Stable sort by label: (order, unique labels, rank of each sorted element within its label)."""
    order = torch.sort(labels, stable=True).indices
    sorted_labels = labels[order]
    uniq, counts = torch.unique_consecutive(sorted_labels, return_counts=True)
    starts = torch.cumsum(counts, 0) - counts
    group_of = torch.repeat_interleave(torch.arange(len(uniq), device=labels.device), counts)
    rank = torch.arange(len(labels), device=labels.device) - starts[group_of]
    return order, group_of, rank


def _refine(corr_a: Tensor, corr_b: Tensor, scores: Tensor, T: Tensor, threshold: float,
            iters: int) -> Tensor:
    for _ in range(iters):
        mask = inlier_mask(corr_a, corr_b, T, threshold)
        if int(mask.sum()) < 3:
            break
        T = weighted_kabsch(corr_a, corr_b, scores * mask.to(scores.dtype))
    return T


def _skew(v: Tensor) -> Tensor:
    """(N, 3) -> (N, 3, 3) cross-product matrices: _skew(v) @ x = v x x."""
    z = torch.zeros_like(v[:, 0])
    return torch.stack([torch.stack([z, -v[:, 2], v[:, 1]], 1), torch.stack([v[:, 2], z, -v[:, 0]], 1),
                        torch.stack([-v[:, 1], v[:, 0], z], 1)], 1)


def refine_point_to_plane(corr_a: Tensor, corr_b: Tensor, normals_b: Tensor, scores: Tensor, T: Tensor,
                          threshold: float, iters: int = 5, point_weight: float = 0.1, kernel: float = 0.1) -> Tensor:
    """Gauss-Newton on the correspondences within `threshold` of each other under T: the squared
    distance of T a to the plane of b (normal `normals_b`) plus `point_weight` times the squared
    point distance, weighted by `scores` and by a Cauchy kernel of scale `kernel` (metres) on the
    plane distance. Two clouds sampled apart put matched points up to a voxel apart along their
    common surface; the plane residual ignores that offset, and the small point term keeps the pose
    fixed along surfaces that leave it free (a tunnel's axis)."""
    dtype = torch.float64
    a, b, n, w = corr_a.to(dtype), corr_b.to(dtype), normals_b.to(dtype), scores.to(dtype)
    T = T.to(dtype)
    eye3 = torch.eye(3, dtype=dtype, device=a.device)
    for _ in range(iters):
        p = apply(T, a)
        m = torch.linalg.vector_norm(p - b, dim=1) < threshold
        if int(m.sum()) < 6:
            break
        p, q, nm, wm = p[m], b[m], n[m], w[m]
        J = torch.cat([torch.cross(p, nm, dim=1), nm], 1)  # d(n . (p - q)) / d(rotation, translation)
        r = ((p - q) * nm).sum(1)
        wm = wm / (1 + (r / kernel) ** 2)
        A, g = (J * wm[:, None]).T @ J, (J * wm[:, None]).T @ r
        if point_weight > 0:
            Jp = torch.cat([-_skew(p), eye3.expand(len(p), 3, 3)], 2)  # (M, 3, 6)
            A = A + point_weight * torch.einsum("m,mki,mkj->ij", wm, Jp, Jp)
            g = g + point_weight * torch.einsum("m,mki,mk->i", wm, Jp, p - q)
        xi = (-torch.linalg.solve(A + 1e-9 * torch.eye(6, dtype=dtype, device=a.device), g)).cpu().numpy()
        T = torch.as_tensor(se3.make(se3.so3_exp(xi[:3]), xi[3:]), dtype=dtype, device=a.device) @ T
    return T.to(corr_a.dtype)


def _kabsch_from_moments(W: Tensor, Sa: Tensor, Sb: Tensor, Sab: Tensor) -> Tensor:
    """Weighted Kabsch from summed moments (H,), (H, 3), (H, 3), (H, 3, 3) = sum w, w a, w b, w a b^T."""
    ca, cb = Sa / W[:, None], Sb / W[:, None]
    R = _proper_rotation(Sab - W[:, None, None] * ca[:, :, None] * cb[:, None, :])
    T = torch.eye(4, dtype=W.dtype, device=W.device).repeat(len(W), 1, 1)
    T[:, :3, :3] = R
    T[:, :3, 3] = cb - (R @ ca[:, :, None])[:, :, 0]
    return T


def _patch_pair_hypotheses(src: Tensor, tgt: Tensor, w: Tensor, strongest: int) -> Tensor:
    """Kabsch over the matches of every two of the `strongest` patch pairs (by summed score) together.

    A patch spans a few metres, so its own matches pin the rotation poorly: a patch pair half of whose
    matches are right can still give a pose too far off for its inliers to be counted. Two patches
    metres apart pin it. Moments are summed in float64 about the matches' centroid."""
    w = w.double()
    centre_a = (w[..., None] * src.double()).sum((0, 1)) / w.sum().clamp_min(1e-12)
    centre_b = (w[..., None] * tgt.double()).sum((0, 1)) / w.sum().clamp_min(1e-12)
    a, b = src.double() - centre_a, tgt.double() - centre_b
    W, Sa, Sb = w.sum(1), (w[..., None] * a).sum(1), (w[..., None] * b).sum(1)
    Sab = torch.einsum("gl,gli,glj->gij", w, a, b)
    top = torch.argsort(W, descending=True)[:strongest]
    i, j = torch.triu_indices(len(top), len(top), 1, device=src.device)
    i, j = top[i], top[j]
    T = _kabsch_from_moments(W[i] + W[j], Sa[i] + Sa[j], Sb[i] + Sb[j], Sab[i] + Sab[j])
    T[:, :3, 3] += centre_b - (T[:, :3, :3] @ centre_a[:, None])[..., 0]  # back from the centred frames
    return T.to(src.dtype)


def lgr(corr_a: Tensor, corr_b: Tensor, scores: Tensor, corr_patch: Tensor, inlier_threshold: float = 0.45,
        refine_iters: int = 5, min_patch_matches: int = 3, return_inliers: bool = False,
        patch_pairs: int = 32, normals_b: Tensor | None = None, point_weight: float = 0.1
        ) -> tuple[Tensor, int] | tuple[Tensor, int, Tensor]:
    """Local-to-global registration.

    Hypotheses: one per patch pair (label in `corr_patch`) with at least `min_patch_matches` matches,
    by weighted Kabsch on that pair's matches (weights = `scores`), and one per two of the
    `patch_pairs` strongest patch pairs together (0: the paper's one per patch pair only). Every
    hypothesis is scored by its inlier count (residual < `inlier_threshold`) over all matches; the
    best is refined `refine_iters` times by weighted Kabsch on its inliers, then, with `normals_b`
    (the target normal at each corr_b), as many times point-to-plane (`refine_point_to_plane`).
    Returns (T (4, 4), number of inliers), plus the final inlier mask (C,) when `return_inliers`.
    Fewer than 3 matches: identity, 0."""
    C = corr_a.shape[0]
    eye = torch.eye(4, dtype=corr_a.dtype, device=corr_a.device)
    if C < 3:
        empty = torch.zeros(C, dtype=torch.bool, device=corr_a.device)
        return (eye, 0, empty) if return_inliers else (eye, 0)
    scores = scores.to(corr_a.dtype)
    order, group_of, rank = _group_by(corr_patch)
    sizes = torch.bincount(group_of)
    keep_group = sizes >= min_patch_matches
    if bool(keep_group.any()):
        # Pack every kept patch pair's matches into a zero-weight-padded (G, L, 3) batch.
        new_id = torch.cumsum(keep_group.long(), 0) - 1
        sel = keep_group[group_of]
        g, r, idx = new_id[group_of][sel], rank[sel], order[sel]
        G, L = int(keep_group.sum()), int(sizes[keep_group].max())
        src = corr_a.new_zeros(G, L, 3)
        tgt = corr_a.new_zeros(G, L, 3)
        w = corr_a.new_zeros(G, L)
        src[g, r] = corr_a[idx]
        tgt[g, r] = corr_b[idx]
        w[g, r] = scores[idx]
        hypotheses = weighted_kabsch(src, tgt, w)
        if patch_pairs > 1 and G > 1:
            hypotheses = torch.cat([hypotheses, _patch_pair_hypotheses(src, tgt, w, patch_pairs)])
        counts = _count_inliers(corr_a, corr_b, hypotheses, inlier_threshold)
        T = hypotheses[int(torch.argmax(counts))]
    else:
        T = weighted_kabsch(corr_a, corr_b, scores)
    T = _refine(corr_a, corr_b, scores, T, inlier_threshold, refine_iters)
    if normals_b is not None:
        T = refine_point_to_plane(corr_a, corr_b, normals_b, scores, T, inlier_threshold, refine_iters, point_weight)
    mask = inlier_mask(corr_a, corr_b, T, inlier_threshold)
    n = int(mask.sum())
    return (T, n, mask) if return_inliers else (T, n)


def ransac(corr_a: Tensor, corr_b: Tensor, threshold: float = 0.3, iterations: int = 50000,
           sample_size: int = 4, seed: int = 0, batch: int = 1024, refine_iters: int = 3,
           return_inliers: bool = False) -> tuple[Tensor, int] | tuple[Tensor, int, Tensor]:
    """RANSAC over correspondences, `batch` minimal samples solved and scored at once.

    Samples come from a CPU generator seeded with `seed`, so the result is the same on every device.
    The best hypothesis (most inliers) is refined by least squares on its inliers. Returns
    (T (4, 4), number of inliers) [, inlier mask]."""
    C = corr_a.shape[0]
    eye = torch.eye(4, dtype=corr_a.dtype, device=corr_a.device)
    if C < 3:
        empty = torch.zeros(C, dtype=torch.bool, device=corr_a.device)
        return (eye, 0, empty) if return_inliers else (eye, 0)
    gen = torch.Generator().manual_seed(seed)
    best_T, best_count = eye, -1
    done = 0
    while done < iterations:
        n = min(batch, iterations - done)
        idx = torch.randint(0, C, (n, sample_size), generator=gen).to(corr_a.device)
        hypotheses = weighted_kabsch(corr_a[idx], corr_b[idx])
        counts = _count_inliers(corr_a, corr_b, hypotheses, threshold)
        k = int(torch.argmax(counts))
        if int(counts[k]) > best_count:
            best_count, best_T = int(counts[k]), hypotheses[k]
        done += n
    T = _refine(corr_a, corr_b, torch.ones_like(corr_a[:, 0]), best_T, threshold, refine_iters)
    mask = inlier_mask(corr_a, corr_b, T, threshold)
    n_in = int(mask.sum())
    return (T, n_in, mask) if return_inliers else (T, n_in)


def reliability_score(scores: Tensor, inlier_mask: Tensor) -> float:
    """Mean assignment score of the final (inlier) correspondences; 0 when there are none."""
    mask = inlier_mask.bool()
    if not bool(mask.any()):
        return 0.0
    return float(scores[mask].float().mean())


__all__ = ["weighted_kabsch", "apply", "residuals", "inlier_mask", "lgr", "refine_point_to_plane", "ransac",
           "reliability_score"]
