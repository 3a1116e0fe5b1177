# Settings shared by every SLAM config; the components come from the configs that build on this.
defaults:
  - dataset: sim
  - backend: isam2
output_dir: outputs/slam
resume: false
tracking:
  keyframe:
    distance: 1.0
    max_scans: 10
    degenerate_interval: 1.0
  scan_filter:
    min_points: 100
    max_coordinate: 1000.0
    max_range: 120.0
  use_odometry_information: false
  rotation_sigma: 0.01
  translation_sigma: 0.05
  degenerate_sigma: 10.0
relocalization:
  enabled: false
  rho_r: 0.5
  rho_s: 0.3
  rate_hz: 2.5
  max_degeneracy: 0.0
  registration: null
  retrieval: null
loop_closing:
  enabled: true
  rho_s: 0.4
  exclude_recent: 100
  top_k: 1
  rate_hz: 1.0
  min_score: 0.3
  max_degeneracy: 0.05
  initial_guess: none
  max_discrepancy_sigmas: 4.0   # loops farther from the graph than this (odometry covariance + drift) are rejected
  drift: 0.05                   # odometry drift allowance, metres per metre of path
system:
  mode: sync
  max_frames: 0
  checkpoint_every: 200
  progress: true
