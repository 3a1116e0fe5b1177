# Shared training settings (the paper's stage-1 recipe); the strategy files below start from it.
defaults:
  - model: small
strategy: registration
output_dir: outputs/train/${strategy}
seed: 0
threads: 1  # torch threads per process: on a shared 2-core CPU one thread is 5-10x faster than two
device: auto  # auto: CUDA when present (one process per GPU under torchrun), else CPU
amp: bf16  # mixed precision on CUDA only: bf16 | fp16 | none
resume: false
resume_from: null  # with resume=true and no last.pt in output_dir: continue from this training state
init: null
epochs: 40
steps_per_epoch: null
save_every_steps: 0
log_every: 10
progress: true
validate: true
optimizer:
  lr: 1.0e-4
  weight_decay: 0.0
  decay: 0.95
  decay_every: 4
  grad_clip: null
loss:  # official weights
  sparse: 1.0
  dense: 5.0
  penalty: 1.0
  keypoint: 0.25
  triplet: 1.0
  triplet_margin: 0.5
  batch_triplet: 0.0         # not in the paper; linear_probe only: each positive against every anchor's negative
  batch_triplet_margin: 0.5
  batch_triplet_positive: hardest  # hardest | nearest (the positive a top-1 retrieval returns)
augment:
  enabled: true
  yaw_deg: 360.0
  shift: 2.0
  scale: [0.8, 1.2]
  noise: 0.005
  # Sensor-like degradations in each cloud's sensor frame, each with a probability (0: off)
  decimate_prob: 0.0          # keep every k-th ring, k from decimate_factors
  decimate_factors: [2, 4]
  sector_prob: 0.0            # a blind sector of sector_deg degrees at a random azimuth
  sector_deg: [20.0, 120.0]
  crop_prob: 0.0              # crop at a horizontal range drawn from crop_range (m)
  crop_range: [20.0, 50.0]
  dropout_prob: 0.0           # drop a share of the points drawn from dropout
  dropout: [0.1, 0.6]
  degrade_shared: true        # one draw per pair for both clouds (one sensor); false: each its own
retrieval:
  batch: 6
  positives: 6
  negatives: 6
  max_cached: null
  reset_head: false          # linear_probe: draw the global head afresh before k-means (start from a shipped file)
  ema: 0.0                   # linear_probe: decay of a moving average of the head's weights, validated and saved
data:
  cache_dir: cache/train
  stride: 5
  max_range: null
  store_voxel: 0.1
  azimuths: null
  continuous: [1.0, 15.0]
  max_time_gap: 20.0
  loop_distance: 10.0
  min_time_gap: 50.0
  loop_fraction: 0.5
  val_pairs: 16
  # Sequences evaluated with every validation, as report_* columns of epochs.csv, and never used to
  # choose best.pt: held-out sequences may go here (and only here).
  report: []
  report_pairs: 16
  overlap_radius: 30.0
  positive_overlap: 0.3
  negative_distance: 50.0
  val_scans: null  # retrieval validation: all scans of each val sequence, or at most N evenly spaced
  num_workers: 0
  # Held out of training: the campus and highway worlds, the OS1-64 and OS1-128 sensors, and the
  # world seeds 150 (town) and 250 (suburb). Validation uses the held-out town seed.
  train:
    - {preset: sim-town-00, seed: 100, stride: 5}
    - {preset: sim-town-01, seed: 101, stride: 5}
    - {preset: sim-suburb-00, seed: 200, stride: 5}
    - {preset: sim-tunnel-00, seed: 500, stride: 10}
    - {preset: sim-tunnel-01, seed: 501, stride: 10}
  val:
    - {preset: sim-town-00, seed: 150, stride: 12}
