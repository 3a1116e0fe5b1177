# The shipped weights/lcrnet_sim.pt, stage 2: a semi-online linear probe of the global head on the
# frozen stage-1 backbone of sim_small (same data and crop). Sized for ~40 minutes on one thread of
# the shared CPU: 600 scans' features cached (~8 min), the NetVLAD clusters initialised by k-means on
# them (retrieval.init_clusters), then 12 epochs of 50 steps of 6 anchors x (6 positives, 6 negatives).
# Adam 5e-4: at 5e-3 the first steps move the 2 M projection weights by ~50 % and the descriptors
# collapse (all places alike), a state the squared-distance triplet cannot leave.
defaults:
  - sim_small
strategy: linear_probe
output_dir: outputs/train/sim_small_probe
init: outputs/train/sim_small/best.pt
epochs: 12
steps_per_epoch: 50
save_every_steps: 10
log_every: 5
optimizer:
  lr: 5.0e-4
retrieval:
  batch: 6
  positives: 6
  negatives: 6
  max_cached: 600
