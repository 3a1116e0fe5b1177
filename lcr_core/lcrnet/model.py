"""LCR-Net assembled: encoder -> (RoFormer -> VoteEncoder -> nodes; KPDecoder -> dense) -> matching
-> solver, and encoder -> NetVLAD for retrieval.

Each scan is encoded on its own (`encode`), so a keyframe's features can be cached and matched
against many candidates (`match`). GroupNorm statistics are therefore per scan, in training too.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from lcr_core.errors import ConfigError
from lcr_core.lcrnet.backbone import KPDecoder, KPEncoder
from lcr_core.lcrnet.global_head import NetVLAD
from lcr_core.lcrnet.preprocess import Pyramid, build_pyramid
from lcr_core.lcrnet.roformer import RoFormer
from lcr_core.lcrnet.vote import VoteEncoder

Tensor = torch.Tensor


@dataclass
class ModelConfig:
    """Every size and switch of the network (defaults: the paper's full model on KITTI)."""

    # input and KPEncoder / KPDecoder
    voxel_size: float = 0.3
    widths: list[int] = field(default_factory=lambda: [128, 256, 512, 1024])
    radius_factor: float = 4.25  # KPConv radius = factor x voxel size of the stage
    sigma_factor: float = 2.0  # KPConv influence extent = factor x voxel size
    neighbor_limits: list[int] = field(default_factory=lambda: [64, 65, 74, 80])
    groups: int = 32
    dense_dim: int = 128
    # 3D-RoFormer++
    roformer_hidden: int = 128
    d_model: int = 256
    heads: int = 4
    attention_blocks: list[str] = field(default_factory=lambda: ["self", "cross"] * 4)
    rotary: str = "linear"  # linear | nonlinear | linear_no_penalty | vanilla
    # VoteEncoder
    vote: str = "full"  # full | no_kpconv | no_centroid | none | kpencoder5
    vote_hidden: int = 512
    max_offset: float = 4.2
    cluster_radius: float = 2.4
    aggregation_radius: float = 10.2
    node_radius: float = 20.4
    aggregation_limit: int = 64
    node_limit: int = 32
    node_blocks: int = 2
    node_dim: int = 512
    # global head
    clusters: int = 64
    global_dim: int = 256
    context_gating: bool = True
    # matching head (part B's DenseMatchingHead)
    sinkhorn_iters: int = 100
    num_correspondences: int | None = None
    patch_size: int = 128
    dustbin_init: float = 1.0
    # solver
    solver: str = "lgr"  # lgr | ransac
    inlier_threshold: float = 0.45
    refine_iters: int = 5
    ransac_threshold: float = 0.3
    ransac_iterations: int = 50000
    # losses
    keypoint_weight: float = 1.0
    penalty_weight: float = 1.0
    sparse_weight: float = 1.0
    dense_weight: float = 1.0
    triplet_weight: float = 1.0
    triplet_margin: float = 0.5
    overlap_head: bool = False  # a node-overlap classifier trained by the node-overlap BCE
    overlap_weight: float = 1.0
    sparse_gamma: float = 0.5
    dense_positive: float = 0.45
    dense_negative: float = 0.9
    # training-time ground-truth node correspondences (patch overlap under the true pose)
    overlap_radius: float = 0.6
    positive_overlap: float = 0.1
    max_gt_node_corr: int = 128
    score: str = "inlier_ratio"  # inlier_ratio | confidence (mean assignment score of the inliers)

    @classmethod
    def from_dict(cls, values: dict) -> ModelConfig:
        """Build from a mapping (e.g. a configs/model/*.yaml node); unknown keys are an error."""
        if not isinstance(values, dict):  # an OmegaConf node: plain containers, so checkpoints stay portable
            from omegaconf import OmegaConf

            values = OmegaConf.to_container(values, resolve=True)
        values = {k: list(v) if isinstance(v, tuple) else v for k, v in dict(values).items() if k != "name"}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"model config: unknown key(s) {', '.join(unknown)}; keys: {', '.join(sorted(known))}")
        cfg = cls(**values)
        cfg.validate()
        return cfg

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def validate(self) -> None:
        if len(self.neighbor_limits) != len(self.widths):
            raise ConfigError(f"model.neighbor_limits has {len(self.neighbor_limits)} entries for "
                              f"{len(self.widths)} encoder stages (model.widths)")
        if self.solver not in ("lgr", "ransac"):
            raise ConfigError(f"model.solver={self.solver!r}; choices: lgr, ransac")
        if self.score not in ("inlier_ratio", "confidence"):
            raise ConfigError(f"model.score={self.score!r}; choices: inlier_ratio, confidence")
        if self.d_model % self.heads or (self.d_model // self.heads) % 2:
            raise ConfigError(f"model.d_model={self.d_model} must split into model.heads={self.heads} even parts")

    @property
    def num_levels(self) -> int:
        return len(self.widths)

    @property
    def stage_voxel(self) -> float:
        return self.voxel_size * 2 ** (self.num_levels - 1)


@dataclass
class ScanFeatures:
    """What `encode` keeps of one scan: enough to describe it and to match it later."""

    points: Tensor  # (N0, 3) level-0 points (0.3 m voxels)
    coarse_points: Tensor  # (N4, 3) S4 points
    coarse_feats: Tensor  # (N4, w4) S4 encoder features
    descriptor: Tensor  # (G,) global descriptor
    dense: Tensor | None = None  # (N0, dense_dim), None until decoded
    levels: list[Tensor] | None = None  # encoder features, kept only while `dense` is not decoded
    pyramid: Pyramid | None = None


class LCRNet(nn.Module):
    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        cfg = config or ModelConfig()
        cfg.validate()
        self.config = cfg
        w = list(cfg.widths)
        self.encoder = KPEncoder(1, w, cfg.voxel_size, cfg.radius_factor, cfg.sigma_factor, cfg.groups)
        self.decoder = KPDecoder(w, cfg.dense_dim, cfg.groups)
        self.global_head = NetVLAD(w[-1], cfg.clusters, cfg.global_dim, cfg.context_gating)
        self.roformer = RoFormer(w[-1], cfg.roformer_hidden, cfg.d_model, cfg.heads, cfg.attention_blocks, cfg.rotary)
        self.vote = VoteEncoder(cfg.d_model, cfg.node_dim, cfg.vote_hidden, cfg.max_offset, cfg.cluster_radius,
                                cfg.aggregation_radius, cfg.node_radius, cfg.aggregation_limit, cfg.node_limit,
                                cfg.node_blocks, cfg.sigma_factor / cfg.radius_factor, cfg.groups, cfg.vote,
                                cfg.stage_voxel)
        from lcr_core.lcrnet.matching import DenseMatchingHead  # part B's head

        self.matching = DenseMatchingHead(node_dim=cfg.node_dim, dense_dim=cfg.dense_dim, iters=cfg.sinkhorn_iters,
                                          num_correspondences=cfg.num_correspondences, patch_size=cfg.patch_size,
                                          dustbin_init=cfg.dustbin_init)
        # Optional (off in the shipped checkpoint): per-node logits of "overlaps the other scan".
        self.overlap_head = nn.Linear(cfg.node_dim, 1) if cfg.overlap_head else None

    # ---- data ---------------------------------------------------------------------------------
    def pyramid(self, points: np.ndarray | Tensor) -> Pyramid:
        """The pyramid of one cloud with this model's voxel size and neighbour limits (data-loader work).

        The decoder's upsampling indices are left to the decoder: retrieval mode never needs them."""
        cfg = self.config
        pts = points.detach().cpu().numpy() if isinstance(points, Tensor) else np.asarray(points)
        pyr = build_pyramid([pts], cfg.voxel_size, cfg.num_levels, cfg.radius_factor, cfg.neighbor_limits,
                            upsampling=False)
        return pyr.to(self._device())

    def _device(self) -> torch.device:
        return next(self.parameters()).device

    # ---- per-scan encoding --------------------------------------------------------------------
    def encode(self, pyramid: Pyramid, dense: bool = True) -> ScanFeatures:
        """Encoder features, global descriptor and (when `dense`) the decoded 0.3 m features of one scan."""
        if len(pyramid.lengths[0]) != 1:
            raise ValueError(f"encode takes the pyramid of one scan, got a batch of {len(pyramid.lengths[0])}")
        levels = self.encoder(pyramid)
        descriptor = self.global_head(levels[-1])[0]
        feats = ScanFeatures(pyramid.points[0], pyramid.points[-1], levels[-1], descriptor,
                             levels=levels, pyramid=pyramid)
        if dense:
            self.decode(feats)
        return feats

    def decode(self, feats: ScanFeatures) -> Tensor:
        if feats.dense is None:
            feats.dense = self.decoder(feats.pyramid, feats.levels)
            feats.levels, feats.pyramid = None, None  # the cache keeps only what matching needs
        return feats.dense

    def describe(self, pyramid: Pyramid) -> Tensor:
        """Retrieval mode: encoder + global head only -> (G,) unit descriptor."""
        return self.encode(pyramid, dense=False).descriptor

    # ---- pairwise matching --------------------------------------------------------------------
    def match(self, fa: ScanFeatures, fb: ScanFeatures, solve: bool | None = None,
              gt_transform: Tensor | np.ndarray | None = None) -> dict:
        """Registration of scan a onto scan b from cached features. Returns every intermediate output
        and, when `solve` (default: in eval mode), 'transform' (4x4, a -> b), 'score', 'num_inliers'.

        `gt_transform` (a -> b) is used in training mode only: the dense stage then runs on the
        ground-truth node correspondences (patches that overlap under the true pose)."""
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        xa, xb, thetas = self.roformer(fa.coarse_points, fa.coarse_feats, fb.coarse_points, fb.coarse_feats)
        t1 = time.perf_counter()
        va, vb = self.vote(fa.coarse_points, xa), self.vote(fb.coarse_points, xb)
        t2 = time.perf_counter()
        da, db = self.decode(fa), self.decode(fb)
        t3 = time.perf_counter()
        supervision = {}
        if gt_transform is not None and self.training:
            supervision = self._gt_node_correspondences(va["nodes"], vb["nodes"], fa.points, fb.points, gt_transform)
        out = self.matching(va["nodes"], va["node_feats"], vb["nodes"], vb["node_feats"], fa.points, da, fb.points, db,
                            **{k: v for k, v in supervision.items() if k != "overlaps"})
        if "overlaps" in supervision:
            out["overlaps"] = supervision["overlaps"]
        t4 = time.perf_counter()
        timings.update(roformer=t1 - t0, vote=t2 - t1, decoder=t3 - t2, matching=t4 - t3)
        out.update(thetas=thetas, votes_a=va["votes"], votes_b=vb["votes"], nodes_a=va["nodes"], nodes_b=vb["nodes"],
                   node_feats_a=va["node_feats"], node_feats_b=vb["node_feats"], labels_a=va["labels"],
                   labels_b=vb["labels"], coarse_points_a=fa.coarse_points, coarse_points_b=fb.coarse_points,
                   points_a=fa.points, points_b=fb.points, descriptor_a=fa.descriptor, descriptor_b=fb.descriptor)
        if self.overlap_head is not None:
            out.update(overlap_logits_a=self.overlap_head(va["node_feats"]).squeeze(-1),
                       overlap_logits_b=self.overlap_head(vb["node_feats"]).squeeze(-1))
        if solve if solve is not None else not self.training:
            with torch.no_grad():
                transform, mask = self.solve(out["corr_a"], out["corr_b"], out["corr_scores"], out["corr_patch"])
            n, inliers = len(out["corr_a"]), int(mask.sum())
            ratio = inliers / n if n else 0.0
            confidence = float(out["corr_scores"][mask].mean()) if inliers else 0.0
            out.update(transform=transform, num_inliers=inliers, inlier_ratio=ratio, confidence=confidence,
                       score=ratio if self.config.score == "inlier_ratio" else confidence)
            timings["solver"] = time.perf_counter() - t4
        out["timings"] = timings
        return out

    def solve(self, corr_a: Tensor, corr_b: Tensor, scores: Tensor, corr_patch: Tensor) -> tuple[Tensor, Tensor]:
        """(T (4, 4) a -> b, inlier mask (C,)) from the dense correspondences with the configured solver."""
        from lcr_core.geometry import solvers

        cfg = self.config
        if cfg.solver == "lgr":
            T, _, mask = solvers.lgr(corr_a, corr_b, scores, corr_patch, inlier_threshold=cfg.inlier_threshold,
                                     refine_iters=cfg.refine_iters, return_inliers=True)
        else:
            T, _, mask = solvers.ransac(corr_a, corr_b, threshold=cfg.ransac_threshold,
                                        iterations=cfg.ransac_iterations, return_inliers=True)
        return T, mask

    @torch.no_grad()
    def _gt_node_correspondences(self, nodes_a: Tensor, nodes_b: Tensor, points_a: Tensor, points_b: Tensor,
                                 gt_transform: Tensor | np.ndarray) -> dict[str, Tensor]:
        from lcr_core.lcrnet import targets
        from lcr_core.lcrnet.matching import point_to_node_patches

        cfg = self.config
        T = torch.as_tensor(np.asarray(gt_transform) if not isinstance(gt_transform, Tensor) else gt_transform,
                            dtype=points_a.dtype, device=points_a.device)
        patches_a = point_to_node_patches(points_a, nodes_a.detach(), cfg.patch_size)
        patches_b = point_to_node_patches(points_b, nodes_b.detach(), cfg.patch_size)
        overlaps = targets.patch_overlaps(nodes_a.detach(), nodes_b.detach(), points_a, points_b, patches_a,
                                          patches_b, T, cfg.overlap_radius)
        corr, values = targets.gt_node_correspondences(overlaps, cfg.positive_overlap, return_overlaps=True)
        result = {"patches_a": patches_a, "patches_b": patches_b, "overlaps": overlaps}
        if len(corr):
            if len(corr) > cfg.max_gt_node_corr:  # the most overlapping pairs carry the cleanest targets
                corr = corr[torch.topk(values, cfg.max_gt_node_corr).indices]
            result["gt_node_corr"] = corr
        return result

    @torch.no_grad()
    def register_points(self, source: np.ndarray, target: np.ndarray) -> dict:
        """Convenience for one pair of raw clouds (N, 3) in eval mode: {'transform' (4x4 float64 numpy,
        source -> target), 'score', 'num_inliers', 'correspondences', 'timings'}."""
        out = self.match(self.encode(self.pyramid(source)), self.encode(self.pyramid(target)), solve=True)
        return {"transform": out["transform"].double().cpu().numpy(), "score": out["score"],
                "confidence": out["confidence"], "num_inliers": out["num_inliers"],
                "correspondences": len(out["corr_a"]), "timings": out["timings"]}

    def forward(self, batch: dict, mode: str = "registration") -> dict:
        """batch: 'pyramid_a', 'pyramid_b' (registration) or 'pyramid' (retrieval), each of one scan.

        Registration returns `match`'s dict; retrieval returns {'descriptor': (G,)}. Ground truth
        in the batch is never read here (only by `compute_losses`)."""
        if mode == "retrieval":
            return {"descriptor": self.describe(batch["pyramid"])}
        if mode != "registration":
            raise ValueError(f"mode={mode!r}; use 'registration' or 'retrieval'")
        gt = batch.get("transform") if self.training else None
        return self.match(self.encode(batch["pyramid_a"]), self.encode(batch["pyramid_b"]), gt_transform=gt)

    # ---- training -----------------------------------------------------------------------------
    def compute_losses(self, outputs: dict, batch: dict) -> dict[str, Tensor]:
        """All training losses. batch['transform']: ground truth (4, 4) taking a's points into b's frame;
        optional batch['negatives']: (K, G) descriptors of scans that do not overlap a."""
        return compute_losses(self.config, self.roformer.uses_penalty, outputs, batch)


def compute_losses(cfg: ModelConfig, use_penalty: bool, outputs: dict, batch: dict) -> dict[str, Tensor]:
    from lcr_core.lcrnet import losses

    T = torch.as_tensor(batch["transform"], dtype=outputs["points_a"].dtype, device=outputs["points_a"].device)
    zero = outputs["points_a"].new_zeros(())
    out: dict[str, Tensor] = {}
    if outputs["votes_a"] is not outputs["coarse_points_a"]:
        # Chamfer between the keypoints of the two scans only where the scans overlap.
        from lcr_core.lcrnet.targets import nearest, transform

        pa, pb = outputs["coarse_points_a"], outputs["coarse_points_b"]
        mask_a = nearest(transform(T, pa), pb)[0] < cfg.stage_voxel
        mask_b = nearest(transform(torch.linalg.inv(T), pb), pa)[0] < cfg.stage_voxel
        l1, l2 = losses.keypoint_losses(outputs["votes_a"], outputs["votes_b"], pa, pb, T,
                                        mask_a.to(pa.device), mask_b.to(pb.device))
        out["keypoint_s1"], out["keypoint_s2"] = cfg.keypoint_weight * l1, cfg.keypoint_weight * l2
    out["penalty"] = cfg.penalty_weight * losses.boundary_penalty(outputs["thetas"]) if use_penalty and \
        outputs["thetas"] else zero
    out.update(_matching_losses(cfg, outputs, T))
    if "negatives" in batch:
        neg = torch.as_tensor(batch["negatives"], device=T.device)
        out["triplet"] = cfg.triplet_weight * losses.triplet_loss(
            outputs["descriptor_a"][None], outputs["descriptor_b"][None], neg[None], margin=cfg.triplet_margin)
    out["total"] = sum(out.values())
    return out


def _matching_losses(cfg: ModelConfig, outputs: dict, T: Tensor) -> dict[str, Tensor]:
    from lcr_core.lcrnet import losses, targets

    overlaps = outputs.get("overlaps")
    if overlaps is None:
        overlaps = targets.patch_overlaps(outputs["nodes_a"].detach(), outputs["nodes_b"].detach(), outputs["points_a"],
                                          outputs["points_b"], outputs["patches_a"], outputs["patches_b"], T,
                                          cfg.overlap_radius)
    sparse = losses.sparse_gap_loss(outputs["sparse_log_assignment"], overlaps, cfg.sparse_gamma, cfg.positive_overlap)
    dense = losses.dense_gap_loss(outputs["dense_log_assignment"], outputs["patch_points_a"],
                                  outputs["patch_points_b"], (outputs["patch_masks_a"], outputs["patch_masks_b"]), T,
                                  cfg.dense_positive, cfg.dense_negative, cfg.sparse_gamma)
    out = {"sparse": cfg.sparse_weight * sparse, "dense": cfg.dense_weight * dense}
    if "overlap_logits_a" in outputs:
        # (N_a,) / (N_b,) targets: nodes that take part in a ground-truth node correspondence
        corr = targets.gt_node_correspondences(overlaps, cfg.positive_overlap)
        la, lb = targets.node_overlap_labels(len(overlaps), overlaps.shape[1], corr)
        bce = losses.node_overlap_bce(outputs["overlap_logits_a"], la) + losses.node_overlap_bce(
            outputs["overlap_logits_b"], lb)
        out["overlap"] = cfg.overlap_weight * 0.5 * bce
    return out
