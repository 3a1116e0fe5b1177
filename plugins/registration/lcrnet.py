"""LCR-Net registration (registration mode): encoder features of both scans (cached per scan and
shared with the `lcrnet` retrieval plugin), 3D-RoFormer++, VoteEncoder, sparse-to-dense matching,
then LGR (`lcrnet_lgr`) or RANSAC (`lcrnet_ransac`) on the dense correspondences.

Reliability score: the mean assignment score of the final (inlier) correspondences, the paper's
score. min_eigenvalue: the degeneracy of the aligned pair, from the target normals of the points
that overlap after alignment (the measure the classical plugins report, so one threshold fits all).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import open3d as o3d
import torch
from scipy.spatial import cKDTree

from lcr_core import se3
from lcr_core.errors import ConfigError
from lcr_core.geometry import solvers
from lcr_core.types import RegistrationResult, Scan
from plugins import lcrnet_common as common
from plugins.registration.verification import alignment_score, degeneracy, point_to_point_information, prepare

SCORES = ("confidence", "inlier_ratio", "fitness")
REFINES = ("point_to_point", "point_to_plane")


class _LCRNetRegistration:
    """Shared body of `lcrnet_lgr` and `lcrnet_ransac`; not registered itself."""

    needs_initial_guess = False  # a global method: the caller's guess is ignored
    solver = ""
    ransac_fallback: float | None = None

    def _setup(self, checkpoint: str, device: str, threads: int, overlap_distance: float, normal_radius: float,
               max_range: float | None, cache_size: int, score: str, icp_refine: list[float],
               icp_refine_voxel: float | None = None, parallel_scans: bool = False,
               icp_refine_max_shift: float = 0.0) -> None:
        self.parallel_scans, self._helper = bool(parallel_scans), None
        self.icp_refine = [float(d) for d in icp_refine]
        if any(not d > 0 for d in self.icp_refine):
            raise ConfigError(f"{self.name}.icp_refine: correspondence distances must be > 0, got {list(icp_refine)}")
        if not icp_refine_max_shift >= 0:
            raise ConfigError(f"{self.name}.icp_refine_max_shift must be >= 0 (0: no limit), got {icp_refine_max_shift}")
        self.icp_refine_max_shift = float(icp_refine_max_shift)
        if icp_refine_voxel is not None and not icp_refine_voxel > 0:
            raise ConfigError(f"{self.name}.icp_refine_voxel must be > 0 or null, got {icp_refine_voxel}")
        self.icp_refine_voxel = icp_refine_voxel
        if score not in SCORES:
            raise ConfigError(f"{self.name}.score={score!r}; choices: {', '.join(SCORES)}")
        self.score_kind = score
        if overlap_distance <= 0 or normal_radius <= 0:
            raise ConfigError(f"{self.name}: overlap_distance ({overlap_distance}) and normal_radius "
                              f"({normal_radius}) must be > 0")
        common.set_threads(threads)
        self.max_range = common.check_max_range(max_range)
        self.checkpoint, self.device, self.threads = checkpoint, device, threads
        self.overlap_distance, self.normal_radius, self.cache_size = overlap_distance, normal_radius, cache_size
        self._model = common.load_model(checkpoint, device)

    @property
    def name(self) -> str:
        return f"lcrnet_{self.solver}"

    @property
    def model(self):
        if self._model is None:
            common.set_threads(self.threads)
            self._model = common.load_model(self.checkpoint, self.device)
        return self._model

    def entry(self, scan: Scan) -> common.ScanEntry:
        """The scan's cached encoder output, decoded to dense features (once)."""
        entry = common.feature_cache(self.model, self.cache_size, self.max_range).get(self.model, scan)
        if entry.features.dense is None:
            with entry.lock, torch.no_grad():
                self.model.decode(entry.features)
        return entry

    def _ready(self, scan: Scan) -> common.ScanEntry:
        """Everything of one scan a registration needs: its decoded features, level-0 geometry and
        polish cloud (all cached with the features)."""
        entry = self.entry(scan)
        with entry.lock:
            self._geometry(entry)
            if self.icp_refine and self.icp_refine_voxel is not None:
                self._polish_cloud(entry, scan)
        return entry

    def _entries(self, source: Scan, target: Scan) -> tuple[common.ScanEntry, common.ScanEntry]:
        """Both scans made ready; with `parallel_scans` the source on a helper thread meanwhile (the
        encoder's torch and compiled kernels release the GIL: the same results in less time)."""
        if not self.parallel_scans or source is target:
            return self._ready(source), self._ready(target)
        if self._helper is None:
            self._helper = ThreadPoolExecutor(1, thread_name_prefix=f"{self.name}-scan")
        pending = self._helper.submit(self._ready, source)
        try:
            fb = self._ready(target)
        finally:
            fa = pending.result()  # waited for even when the target failed: no work left behind
        return fa, fb

    def _geometry(self, entry: common.ScanEntry) -> tuple[np.ndarray, cKDTree, np.ndarray]:
        """Level-0 points, their KD-tree and normals (cached with the features)."""
        if "tree" not in entry.extra:
            pts = entry.features.points.detach().double().cpu().numpy()
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
            pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=self.normal_radius, max_nn=30))
            entry.extra.update(points=pts, tree=cKDTree(pts), normals=np.asarray(pcd.normals).copy(), cloud=pcd)
        return entry.extra["points"], entry.extra["tree"], entry.extra["normals"]

    def _polish_clouds(self, fa: common.ScanEntry, fb: common.ScanEntry, source: Scan, target: Scan
                       ) -> tuple[o3d.geometry.PointCloud, o3d.geometry.PointCloud]:
        """The clouds the ICP polish runs on: the network's level-0 points (its 50 m crop), or with
        `icp_refine_voxel` the whole scans voxelised as the `icp` plugin does (far walls pin a loop's
        translation better than the crop; cached with the features)."""
        if self.icp_refine_voxel is None:
            for entry in (fa, fb):
                self._geometry(entry)  # caches the level-0 cloud with its normals
            return fa.extra["cloud"], fb.extra["cloud"]
        return self._polish_cloud(fa, source), self._polish_cloud(fb, target)

    def _polish_cloud(self, entry: common.ScanEntry, scan: Scan) -> o3d.geometry.PointCloud:
        key = ("scan_cloud", self.icp_refine_voxel, self.normal_radius)  # plugins of one model share entries
        if key not in entry.extra:
            entry.extra[key] = prepare(scan, self.icp_refine_voxel, self.normal_radius)
        return entry.extra[key]

    def _refine(self, source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, T: np.ndarray
                ) -> tuple[np.ndarray, bool]:
        """Point-to-plane ICP from the network's pose, coarse to fine over `icp_refine` distances. Kept
        only if it aligns at least as well as the network's pose by the alignment score (overlap share
        discounted by RMS distance): ICP from a wrong pose settles in a wrong minimum no better than
        where it started. The overlap share alone is not enough: within centimetres of the truth it
        barely moves, and its noise discarded polishes that took loops from ~5 cm to ~1 cm."""
        method = o3d.pipelines.registration.TransformationEstimationPointToPlane()
        criteria = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=30)
        refined, reach = T, self.icp_refine_max_shift
        for distance in self.icp_refine:
            refined = np.array(o3d.pipelines.registration.registration_icp(
                source, target, distance, refined, method, criteria).transformation)
            # Moved farther than its reach: the pose started outside ICP's basin (a wrong match, which
            # ICP drags metres to a wrong minimum at full iterations per stage); stop here.
            if reach > 0 and np.linalg.norm(refined[:3, 3] - T[:3, 3]) > reach:
                return T, False
        last = self.icp_refine[-1]
        def score(pose: np.ndarray) -> float:
            ev = o3d.pipelines.registration.evaluate_registration(source, target, last, pose)
            return alignment_score(ev.fitness, ev.inlier_rmse, last)

        return (refined, True) if score(refined) >= score(T) else (T, False)

    def solve(self, out: dict, target: common.ScanEntry) -> tuple[torch.Tensor, torch.Tensor]:
        """(T (4, 4), inlier mask) from the matching output `out` (`LCRNet.match`); `target` is the
        target scan's entry."""
        raise NotImplementedError

    @torch.no_grad()
    def register(self, source: Scan, target: Scan, initial: np.ndarray | None = None) -> RegistrationResult:
        start = time.perf_counter()
        fa, fb = self._entries(source, target)
        t_encode = time.perf_counter() - start
        out = self.model.match(fa.features, fb.features, solve=False)
        timings = {**out["timings"], "encode": t_encode}
        pose = self._pose(fa, fb, source, target, out, self.solver, self.solve, timings, "")
        if self.ransac_fallback is not None and pose["score"] < self.ransac_fallback:
            # LGR's hypotheses come from matched patches; where few patches match right (large yaw, little
            # overlap) the right correspondences are spread over many patches and only a global
            # consensus over all of them finds the pose.
            alt = self._pose(fa, fb, source, target, out, "ransac", self._ransac, timings, "_fallback")
            pose = alt if alt["score"] > pose["score"] else pose
        n = len(out["corr_a"])
        extras = {**pose["extras"], "solver": pose["solver"], "node_correspondences": int(len(out["node_corr"])),
                  "timings": timings, **self._matches(out)}
        return RegistrationResult(transform=pose["T"], score=float(np.clip(pose["score"], 0.0, 1.0)),
                                  correspondences=n, inliers=pose["inliers"], seconds=time.perf_counter() - start,
                                  min_eigenvalue=extras.pop("min_eigenvalue"), extras=extras)

    def _matches(self, out: dict) -> dict:
        """The node and dense correspondences, for the paper's insight metrics (`lcr eval registration`
        judges them against the true pose): `corr_a` / `corr_b` (dense, source and target frames) and
        `matching` (both clouds' points, nodes and patches, the node pairs and each dense pair's source
        point index), as numpy arrays."""
        def arr(t: torch.Tensor) -> np.ndarray:
            return t.detach().cpu().numpy()

        cfg = self.model.config
        return {"corr_a": arr(out["corr_a"]), "corr_b": arr(out["corr_b"]), "matching": {
            "points_a": arr(out["points_a"]), "points_b": arr(out["points_b"]), "nodes_a": arr(out["nodes_a"]),
            "nodes_b": arr(out["nodes_b"]), "patches_a": arr(out["patches_a"]), "patches_b": arr(out["patches_b"]),
            "node_corr": arr(out["node_corr"]), "corr_index_a": arr(out["corr_index_a"]),
            "overlap_radius": float(cfg.overlap_radius), "positive_overlap": float(cfg.positive_overlap)}}

    def _pose(self, fa, fb, source: Scan, target: Scan, out: dict, solver: str, solve, timings: dict,
              tag: str) -> dict:
        """One estimator's pose over the dense correspondences, ICP-polished and scored (timings keyed
        solver{tag}, icp_refine{tag})."""
        t0 = time.perf_counter()
        T_t, mask = solve(out, fb)
        timings[f"solver{tag}"] = time.perf_counter() - t0
        T = T_t.double().cpu().numpy()
        T = se3.make(se3.orthonormalize(T[:3, :3]), T[:3, 3])
        refined = False
        if self.icp_refine:
            t0 = time.perf_counter()
            T, refined = self._refine(*self._polish_clouds(fa, fb, source, target), T)
            timings[f"icp_refine{tag}"] = time.perf_counter() - t0
        n, inliers = len(out["corr_a"]), int(mask.sum())
        extras = {"confidence": solvers.reliability_score(out["corr_scores"], mask),
                  "inlier_ratio": inliers / n if n else 0.0, "icp_refined": refined, **self._assess(fa, fb, T)}
        score = {"confidence": extras["confidence"], "inlier_ratio": extras["inlier_ratio"],
                 "fitness": extras["aligned_score"]}[self.score_kind]
        return {"T": T, "score": score, "inliers": inliers, "solver": solver, "extras": extras}

    def _ransac(self, out: dict, target: common.ScanEntry | None = None):
        """RANSAC over the dense correspondences (`lcrnet_ransac`'s estimator, `lcrnet_lgr`'s fallback)."""
        T, _, mask = solvers.ransac(out["corr_a"], out["corr_b"], threshold=self.ransac_threshold,
                                    iterations=self.ransac_iterations, seed=self.seed, return_inliers=True)
        return T, mask

    def _assess(self, fa: common.ScanEntry, fb: common.ScanEntry, T: np.ndarray) -> dict:
        src, _, _ = self._geometry(fa)
        tgt, tree, normals = self._geometry(fb)
        moved = src @ T[:3, :3].T + T[:3, 3]
        dist, idx = tree.query(moved, distance_upper_bound=self.overlap_distance)
        hit = np.isfinite(dist)
        lam, weak = degeneracy(normals[idx[hit]]) if hit.any() else (0.0, np.array([1.0, 0.0, 0.0]))
        fitness = float(hit.mean()) if len(hit) else 0.0
        rmse = float(np.sqrt(np.mean(dist[hit] ** 2))) if hit.any() else float("inf")
        aligned = alignment_score(fitness, rmse, self.overlap_distance) if hit.any() else 0.0
        return {"min_eigenvalue": lam, "weak_axis": weak, "fitness": fitness, "inlier_rmse": rmse,
                "aligned_score": aligned, "information": point_to_point_information(tgt[idx[hit]])}

    # SLAM checkpoints pickle the components: the network is reloaded, not pickled.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_model"], state["_helper"] = None, None
        return state


class LCRNetLGR(_LCRNetRegistration):
    """Registration plugin `lcrnet_lgr`: local-to-global registration (one hypothesis per matched
    patch pair, the one with most inliers refined on its inliers).

    inlier_threshold / refine_iters: null takes the checkpoint's model config.
    patch_pairs: hypotheses also from every two of this many strongest patch pairs together (0: the
    paper's one hypothesis per patch pair; `solvers.lgr`).
    refine: point_to_point (the paper: weighted Kabsch on the inliers) | point_to_plane (then as many
    Gauss-Newton steps on the same inliers' distances to the target's surface, normals from the
    level-0 points; still the network's correspondences only, no re-association).
    point_weight: the share of the point distance kept in the point_to_plane steps.
    overlap_distance: metres within which aligned points count as overlapping (degeneracy, fitness).
    max_range: metres, points farther away horizontally are dropped before encoding (null: keep all).
    score: confidence (the paper's: mean assignment score of the final inliers) | inlier_ratio
    (final inliers / correspondences) | fitness (the classical plugins' score: the share of
    level-0 points within overlap_distance after alignment times 1 - their RMS distance /
    overlap_distance).
    icp_refine: correspondence distances (metres, coarse to fine) of a point-to-plane ICP polish of the
    network's pose on the level-0 points; empty: none (the paper's LGR alone). `fitness` then scores
    the polished pose; `confidence` and `inlier_ratio` stay the network's.
    icp_refine_voxel: null polishes on the level-0 points (the network's crop); a size (metres) polishes
    on the whole scans voxelised at it, as the `icp` plugin registers.
    icp_refine_max_shift: metres (0: no limit); a polish that moves the network's translation farther
    is dropped at that stage and the network's pose kept. Wrong candidates drift metres at full
    iterations per stage, most of their cost; but ICP also rescues a few right matches from metres
    away (docs/lcrnet.md has the measured trade-off), so it is off by default.
    ransac_fallback: null: LGR alone; a score: when LGR's pose scores below it, RANSAC over the same
    correspondences (the checkpoint's threshold, `ransac_iterations` samples) is polished and scored
    too, and the higher score wins (extras `solver` says which).
    parallel_scans: prepare the source scan (encoding, decoding, normals, polish cloud) on a helper
    thread while the target's is prepared: the same results, a pair ~15 % faster when the second core
    is free (`lcr register`, evaluation). Off in the SLAM configs: there the second core prepares the
    next scans, and six paired `make run`s gave no gain (median -0.75 Hz).
    """

    solver = "lgr"

    def __init__(self, checkpoint: str = "weights/lcrnet_sim.pt", device: str = "cpu", threads: int = 1,
                 inlier_threshold: float | None = None, refine_iters: int | None = None,
                 min_patch_matches: int = 3, overlap_distance: float = 0.6, normal_radius: float = 1.0,
                 max_range: float | None = None, score: str = "confidence", cache_size: int = 32,
                 icp_refine: list[float] = [],  # noqa: B006 (a config default)
                 icp_refine_voxel: float | None = None, ransac_fallback: float | None = None,
                 ransac_iterations: int | None = None, seed: int = 0, parallel_scans: bool = False,
                 icp_refine_max_shift: float = 0.0, patch_pairs: int = 32, refine: str = "point_to_plane",
                 point_weight: float = 0.1) -> None:
        if refine not in REFINES or patch_pairs < 0 or point_weight < 0:
            raise ConfigError(f"lcrnet_lgr: refine must be one of {', '.join(REFINES)} (got {refine!r}), "
                              f"patch_pairs >= 0 (got {patch_pairs}), point_weight >= 0 (got {point_weight})")
        self.patch_pairs, self.refine, self.point_weight = int(patch_pairs), refine, float(point_weight)
        self._setup(checkpoint, device, threads, overlap_distance, normal_radius, max_range, cache_size, score,
                    icp_refine, icp_refine_voxel, parallel_scans, icp_refine_max_shift)
        cfg = self._model.config
        self.ransac_fallback = None if ransac_fallback is None else float(ransac_fallback)
        self.ransac_threshold = float(cfg.ransac_threshold)
        self.ransac_iterations = int(cfg.ransac_iterations if ransac_iterations is None else ransac_iterations)
        self.seed = seed
        if self.ransac_iterations < 1:
            raise ConfigError(f"lcrnet_lgr.ransac_iterations must be >= 1, got {self.ransac_iterations}")
        self.inlier_threshold = float(cfg.inlier_threshold if inlier_threshold is None else inlier_threshold)
        self.refine_iters = int(cfg.refine_iters if refine_iters is None else refine_iters)
        self.min_patch_matches = min_patch_matches
        if self.inlier_threshold <= 0 or self.refine_iters < 0 or min_patch_matches < 3:
            raise ConfigError(f"lcrnet_lgr: inlier_threshold must be > 0 (got {self.inlier_threshold}), "
                              f"refine_iters >= 0 (got {self.refine_iters}), min_patch_matches >= 3 "
                              f"(got {min_patch_matches})")

    def solve(self, out, target):
        corr_b, normals = out["corr_b"], None
        if self.refine == "point_to_plane":  # the normal of each dense pair's target point
            level0_normals = torch.as_tensor(self._geometry(target)[2], dtype=corr_b.dtype, device=corr_b.device)
            normals = level0_normals[out["corr_index_b"]]
        T, _, mask = solvers.lgr(out["corr_a"], corr_b, out["corr_scores"], out["corr_patch"],
                                 inlier_threshold=self.inlier_threshold,
                                 refine_iters=self.refine_iters, min_patch_matches=self.min_patch_matches,
                                 return_inliers=True, patch_pairs=self.patch_pairs, normals_b=normals,
                                 point_weight=self.point_weight)
        return T, mask


class LCRNetRANSAC(_LCRNetRegistration):
    """Registration plugin `lcrnet_ransac`: RANSAC over the same dense correspondences (the paper's
    comparison of estimators). threshold / iterations: null takes the checkpoint's model config;
    the other options as `lcrnet_lgr`'s."""

    solver = "ransac"

    def __init__(self, checkpoint: str = "weights/lcrnet_sim.pt", device: str = "cpu", threads: int = 1,
                 threshold: float | None = None, iterations: int | None = None, seed: int = 0,
                 overlap_distance: float = 0.6, normal_radius: float = 1.0, max_range: float | None = None,
                 score: str = "confidence", cache_size: int = 32,
                 icp_refine: list[float] = [],  # noqa: B006 (a config default)
                 icp_refine_voxel: float | None = None, parallel_scans: bool = False,
                 icp_refine_max_shift: float = 0.0) -> None:
        self._setup(checkpoint, device, threads, overlap_distance, normal_radius, max_range, cache_size, score,
                    icp_refine, icp_refine_voxel, parallel_scans, icp_refine_max_shift)
        cfg = self._model.config
        self.ransac_threshold = float(cfg.ransac_threshold if threshold is None else threshold)
        self.ransac_iterations = int(cfg.ransac_iterations if iterations is None else iterations)
        self.seed = seed
        if self.ransac_threshold <= 0 or self.ransac_iterations < 1:
            raise ConfigError(f"lcrnet_ransac: threshold must be > 0 (got {self.ransac_threshold}) and iterations "
                              f">= 1 (got {self.ransac_iterations})")

    def solve(self, out, target):
        return self._ransac(out)
