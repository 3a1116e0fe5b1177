# Stage 1 (registration) on randomized simulated sequences: 64 rand-train-<seed> sequences, each with
# its own sensor (16-128 beams, +-15 to +-45 deg or asymmetric fields, uneven spacing, blind sectors,
# 1.4-2.6 m mounts, 40-120 m range), world (town, suburb, campus, highway, tunnel, alley, square,
# park, mixed; scale randomized) and route (revisits in both directions, lane offsets, 0.5-2 m between
# scans, stops), plus the sensor-like augmentation. No held-out factor reaches training or validation
# (`lcr sim --list`; settings_from_config refuses rand-heldout-* entries), so the rand-heldout-<seed>
# sequences, the 24-40-beam sensors, the yard world and reverse revisits with a blind sector stay
# unseen. Trains from scratch: the shipped weights saw 32-beam scans (sim-suburb-00, sim-tunnel-01).
#
# Data: 800-2,600 frames a sequence (median 1,300), every 6th rendered: 14.4 k cached scans and 85 k
# registration pairs (37 k loop); caching takes 3-80 s a sequence on one CPU thread (about 30 min in
# all). Training: 40 epochs of 500 sampled pairs (20 k steps), a checkpoint every 100 steps.
defaults:
  - base
strategy: registration
output_dir: outputs/train/sim_random
epochs: 40
steps_per_epoch: 500
save_every_steps: 100
optimizer:
  lr: 5.0e-4
  grad_clip: 10.0
augment:
  decimate_prob: 0.3
  sector_prob: 0.3
  crop_prob: 0.3
  dropout_prob: 0.3
data:
  max_range: 50.0
  stride: 6
  val_pairs: 16
  num_workers: 1
  train:
    - {preset: rand-train-0..63, stride: 6}  # rand-train-0 ... rand-train-63
  # reported at every validation, never chosen on: one sequence per held-out factor (sensor; sensor
  # and world; sensor and revisit), the columns of `lcr sweep generalization`
  report:
    - {preset: rand-heldout-0, stride: 12}
    - {preset: rand-heldout-5, stride: 12}
    - {preset: rand-heldout-10, stride: 12}
  report_pairs: 24
  val:
    - {preset: rand-val-0, stride: 12}
    - {preset: rand-val-1, stride: 12}
    - {preset: rand-val-2, stride: 12}
    - {preset: rand-val-3, stride: 12}
