# The paper's system: A-LOAM front-end, LCR-Net relocalization of degenerated keyframes and LCR-Net
# loop closing (NetVLAD retrieval, registration with LGR), iSAM2 back-end.
# Registration: LGR's pose polished by point-to-plane ICP on the whole scans voxelised at 0.4 m
# (icp_refine from 3 m down to 1 m, Scan Context + ICP's schedule; kept only when the alignment score
# rises), scored like the classical plugins (score: fitness). Session 6: chosen over the level-0 polish
# [1.0, 0.5] on the held-out suburb (APE 0.0465 -> 0.0432 m), then run unchanged on the other three:
# sim-demo 0.0155 -> 0.0150, town-01 0.127 -> 0.124, tunnel-02 3.18 -> 3.18 m (README). The paper's
# score, the mean assignment score, does not separate right from wrong registrations for the sim
# weights (right ~0.06-0.13, wrong up to 0.12); `score: confidence` brings it back.
# Thresholds from `lcr calibrate --presets sim-town-00,sim-suburb-00,sim-tunnel-00 --spacing 8
# --max-pairs 40 --exclude-recent 25 aloam_lcrnet dataset.azimuths=1024` (training sequences; session 5:
# the shipped head and the level-0 polish kept by the alignment score; with the whole-scan polish
# above: min_score 0.3821 at precision 1.0, recall 0.85; rho_r 0.391 at precision 1.0):
#   loop closing: min_score 0.3795 at precision 1.0, recall 0.89 (120 pairs, 56 right); 0.41 (the
#   session-3 value, precision 1.0 there at recall 0.84) is kept, stricter;
#   relocalization (--stage relocalization --max-degeneracy 0.05): rho_r 0.4125 at precision 1.0,
#   recall 0.74 (120 pairs, 82 right, 28 degenerate ones rejected); session 3's 0.37 now admits one wrong.
# rho_s (squared L2 on unit descriptors, 0..4): session 10's whitened global head puts the top-1 of
# unrelated places at about 1.1-1.7 (the session-5 head: 0.06-0.2); the same command printed 1.39 at
# the best top-1 F1 (0.848; session 5: 0.122 at 0.742) and min_score 0.4101 at precision 1.0, recall
# 0.897. rho_s is kept loose on purpose (every top-1 is registered; registration decides, SLAM_NOTES).
# Session 10: the finer polish [3, 1.5, 1, 0.5] on 0.2 m voxels wins the suburb with that head (0.0419
# against aloam_sc_icp's 0.0429 m; 0.4 m: 0.0448) but doubles loop closing's time and takes the
# threaded system below 10 Hz on sim-demo, so it stays an override (weights/MODEL_CARD.md).
# Rerun the calibration when the weights change.
defaults:
  - base
  - odometry: aloam
  - retrieval: lcrnet
  - registration: lcrnet_lgr
output_dir: outputs/aloam_lcrnet
registration:
  icp_refine: [3.0, 1.5, 1.0]
  icp_refine_voxel: 0.4
  score: fitness
relocalization:
  enabled: true
  rho_r: 0.41
  rho_s: 2.0            # loose: the registration score decides
  max_degeneracy: 0.05  # as loop closing: a tunnel's slide fits any offset along it
loop_closing:
  rho_s: 2.0            # loose: registration decides (SLAM_NOTES)
  min_score: 0.41
  # Real time on a CPU: only the keyframes the 1 Hz loop-closing thread processes are described
  # (LCR-Net ~0.2 s each) and enter the database; exclude_recent counts those (8 ~ 100 m here).
  describe_every_keyframe: false
  exclude_recent: 8
