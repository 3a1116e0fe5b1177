# Session-5 stage 1, continued: the shipped stage-1 backbone (sim_small, stopped by hand at epoch 24
# with the loss still falling) trained on, with the campus world (seed 410, OS1-128) added to the
# training sequences. Checkpoint choice on held-out seeds of three training world types (town 160,
# suburb 260, campus 420: 24 fixed pairs), none of them an evaluation sequence; the highway world and
# the OS1-64 sensor stay out of training. lr continues where sim_small's decay had reached (~3.7e-4).
# Pyramids are built in the main process (num_workers 0), leaving the second core to other work.
defaults:
  - sim_small
output_dir: outputs/train/sim_small_ft
init: outputs/train/sim_small/best.pt
epochs: 16
steps_per_epoch: 40
optimizer:
  lr: 3.5e-4
data:
  num_workers: 0
  val_pairs: 24
  train:
    - {preset: sim-town-00, seed: 100, stride: 5}
    - {preset: sim-town-01, seed: 101, stride: 5}
    - {preset: sim-suburb-00, seed: 200, stride: 5}
    - {preset: sim-tunnel-00, seed: 500, stride: 10}
    - {preset: sim-tunnel-01, seed: 501, stride: 10}
    - {preset: sim-campus-00, seed: 410, stride: 5}
  val:
    - {preset: sim-town-00, seed: 160, stride: 12}
    - {preset: sim-suburb-00, seed: 260, stride: 12}
    - {preset: sim-campus-00, seed: 420, stride: 12}
