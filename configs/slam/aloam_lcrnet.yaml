# The paper's system: A-LOAM front-end, LCR-Net relocalization of degenerated keyframes and LCR-Net
# loop closing (NetVLAD retrieval, registration with LGR), iSAM2 back-end.
# Thresholds: rho_s on squared L2 descriptor distances (unit descriptors: 0..4), rho_r / min_score
# on the mean assignment score of the final correspondences. The scores of the sim weights are
# small (right registrations ~0.08-0.13): `lcr calibrate aloam_lcrnet dataset.preset=sim-tunnel-00
# --spacing 8 --exclude-recent 25 --max-pairs 40` gave rho_r = 0.0985 (precision 1.0, recall 0.21,
# with the 0.05 degeneracy check) and rho_s = 0.068 at the best F1 (0.61) for the shipped weights
# (k-means-initialised global head); rerun it when the weights change. In the tunnel true and false
# hits overlap in descriptor distance, so rho_s stays loose on purpose and registration decides.
defaults:
  - base
  - odometry: aloam
  - retrieval: lcrnet
  - registration: lcrnet_lgr
output_dir: outputs/aloam_lcrnet
relocalization:
  enabled: true
  rho_r: 0.1
  rho_s: 0.8            # loose: the registration score decides
loop_closing:
  rho_s: 1.0            # loose: registration decides (SLAM_NOTES)
  min_score: 0.1
  # Real time on a CPU: only the keyframes the 1 Hz loop-closing thread processes are described
  # (LCR-Net ~0.2 s each) and enter the database; exclude_recent counts those (8 ~ 100 m here).
  describe_every_keyframe: false
  exclude_recent: 8
