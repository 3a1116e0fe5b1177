# LCR-Net registration mode with local-to-global registration (LGR) on the dense correspondences.
# Score: mean assignment score of the final inliers.
name: lcrnet_lgr
checkpoint: weights/lcrnet_sim.pt
device: cpu
threads: 1
inlier_threshold: null  # metres; null: the checkpoint's model config (0.45)
refine_iters: null      # null: the checkpoint's model config (5)
min_patch_matches: 3    # a patch pair gives a hypothesis when it has this many matches
overlap_distance: 0.6   # metres: aligned points this close count for the degeneracy check
normal_radius: 1.0
max_range: 50.0         # metres (null: all points): weights/lcrnet_sim.pt was trained on scans cropped to 50 m
score: confidence       # confidence (the paper: mean assignment score of the inliers) | inlier_ratio
cache_size: 32
ransac_fallback: null   # a score: below it, RANSAC over the same correspondences is tried too (best score wins)
ransac_iterations: null # the fallback's samples; null: the checkpoint's model config (50000)
parallel_scans: false   # true: the source scan prepared on a second thread (same results; for pairs,
                        # not the SLAM, where the second core prepares the next scans)
patch_pairs: 32         # hypotheses also from every two of the 32 strongest patch pairs (0: the paper's one per patch pair)
refine: point_to_plane  # point_to_point (the paper) | point_to_plane: then Gauss-Newton on the inliers' plane distances
point_weight: 0.1       # share of the point distance kept in the point_to_plane steps
