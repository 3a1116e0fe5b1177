# Settings shared by every SLAM config; the components come from the configs that build on this.
defaults:
  - dataset: sim
  - backend: isam2
output_dir: outputs/slam
resume: false
save_map: false     # true: also write the keyframe map to output_dir/map/ (lcr relocalize reads it)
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
  rotation_sigma: 0.001       # rad per keyframe step (see lcr_core/slam/settings.py)
  translation_sigma: 0.05
  degenerate_sigma_per_metre: 1.0   # weak-axis sigma of a degenerated step, per metre of it
  degenerate_sigma_min: 1.0
relocalization:
  enabled: false
  rho_r: 0.5
  rho_s: 0.3
  rate_hz: 2.5
  max_degeneracy: 0.0
  # > 0 (m): a degenerate pair is still accepted when min_axial_points of its points on surfaces facing
  # the weak axis line up and part when it slides this far along it, either way (a tunnel fixture holds
  # it); the edge's sigma along the axis is then observable_sigma. 0: the paper's rule (settings.py).
  observability_shift: 0.0
  observable_sigma: 0.5
  min_axial_points: 30
  observability_distance: 0.3
  observability_voxel: 0.3
  axial_search: 0.0   # > 0 (m): search a degenerate pair's weak axis (up to the odometry's sigma) for its best fit
  axial_step: 0.5
  confirm_observable: false   # true: such a pair's pinning surfaces must be static (moving cars align too):
  confirm_share: 0.5          # this share of them seen again by an older reference
  max_discrepancy_sigmas: 0.0   # > 0: reject registrations this many odometry sigmas off the graph
  relative_score: 0.0   # > 0: at or below rho_r, accept at this share of the keyframe's score against its predecessor
  relative_floor: 0.2   # ... and at least this score
  registration: null
  retrieval: null
loop_closing:
  enabled: true
  rho_s: 0.4
  exclude_recent: 100
  top_k: 1
  rate_hz: 1.0
  describe_every_keyframe: true
  min_score: 0.47                # `lcr calibrate aloam_sc_icp --presets sim-town-00,sim-tunnel-00`: precision 0.99
  max_degeneracy: 0.05
  initial_guess: none
  max_discrepancy_sigmas: 4.0   # loops farther from the graph than this (odometry's own sigma, summed) are rejected
  # > 0: below min_score, accept at this share of what the query keyframe scores against its previous
  # keyframe (the same registration: this sensor's score for a true match here), and at least relative_floor
  relative_score: 0.0
  relative_floor: 0.2
  # > 0: a loop accepted by the relative rule alone enters only with a partner, a loop at most
  # pairwise_window keyframes away whose ends' odometry chains agree with both within this many sigmas
  pairwise_sigmas: 0.0
  pairwise_window: 30
system:
  mode: threaded  # the paper's concurrent threads: tracking keeps its rate while loop closing runs; sync runs the workers inline after each keyframe (deterministic)
  max_frames: 0
  checkpoint_every: 200
  progress: true
  memory_budget: 128MB  # keyframe scans in memory (null: all); the others are spilled to output_dir/state/keyframes/
  mmap_threshold: 1MiB  # allocations this large get their own pages, freed back to the system (null: libc's default)
