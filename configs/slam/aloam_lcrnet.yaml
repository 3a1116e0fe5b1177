# The paper's system: A-LOAM front-end, LCR-Net relocalization of degenerated keyframes and LCR-Net
# loop closing (NetVLAD retrieval, registration with LGR), iSAM2 back-end.
# Registration: LGR's pose polished by point-to-plane ICP on the whole scans voxelised at 0.4 m
# (icp_refine from 3 m down to 0.5 m; kept only when the alignment score rises), scored like the
# classical plugins (score: fitness). On the training sequences' calibration pairs the 0.5 m stage
# brings the median translation error of the right pairs to 7.2 mm (11.3 mm without it) at 0.7 s a
# pair; the same polish on 0.2 m voxels costs twice the loop-closing time.
# The paper's score, the mean assignment score, did not separate right from wrong registrations for
# the stage-1a weights (right ~0.06-0.13, wrong up to 0.12); `score: confidence` selects it.
# Thresholds from `lcr calibrate --presets sim-town-00,sim-suburb-00,sim-tunnel-00 --spacing 8
# --max-pairs 40 --exclude-recent 25 aloam_lcrnet dataset.azimuths=1024` (training sequences, the
# stage-1a weights of weights/MODEL_CARD.md and the polish above):
#   loop closing: min_score 0.4205 at precision 1.0, recall 0.90 (120 pairs, 58 right): the midpoint
#   between the highest wrong score (0.406) and the lowest right one (0.435); 0.42 is used;
#   relocalization (--stage relocalization --max-degeneracy 0.05): rho_r 0.4127 at precision 1.0,
#   recall 0.74 (120 pairs, 80 right, 28 degenerate ones rejected); 0.42 is used.
# rho_s (squared L2 on unit descriptors, 0..4): the whitened global head puts the top-1 of unrelated
# places at about 1.1-1.7; the same command prints 1.122 at the best top-1 F1 (0.811). rho_s is kept
# loose on purpose: every top-1 candidate is registered, and registration decides.
# Both thresholds score the polish's alignment (fitness), not a network output, so they are kept for
# the shipped file, whose transfer matrix (README) accepts no false loop; rerun the calibration for
# weights trained on other data.
defaults:
  - base
  - odometry: aloam
  - retrieval: lcrnet
  - registration: lcrnet_lgr
output_dir: outputs/aloam_lcrnet
registration:
  icp_refine: [3.0, 1.5, 1.0, 0.5]
  icp_refine_voxel: 0.4
  score: fitness
  # The paper's LGR (one hypothesis per patch pair, Kabsch refinement): the SLAM figures in the
  # docs were measured with it, and the polish sets the accuracy here.
  patch_pairs: 0
  refine: point_to_point
relocalization:
  enabled: true
  rho_r: 0.42
  rho_s: 2.0            # loose: the registration score decides
  max_degeneracy: 0.05  # as loop closing: a tunnel's slide fits any offset along it
loop_closing:
  rho_s: 2.0            # loose: registration decides
  min_score: 0.42
  # Real time on a CPU: only the keyframes the 1 Hz loop-closing thread processes are described
  # (LCR-Net ~0.2 s each) and enter the database; exclude_recent counts those (8 ~ 100 m here).
  describe_every_keyframe: false
  exclude_recent: 8
