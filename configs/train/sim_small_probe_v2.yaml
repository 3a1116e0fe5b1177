# Session-5 stage 2: the linear probe with the campus world in training (seed 410, OS1-128), chosen by
# the mean validation AUC over held-out seeds of three training world types (town 160, suburb 260,
# campus 420), by the protocol `lcr eval retrieval` uses. The evaluation seeds (town 150, suburb 250,
# campus 400) and the highway world with the OS1-64 sensor stay out of training and of the choice.
# Session 4 saw the held-out AUC peak after the first 100 steps at lr 2e-4 and fall after: here
# smaller steps (1e-4), epochs of 25 steps validated each, and epoch 0 (the k-means head) competes.
defaults:
  - sim_small_probe
output_dir: outputs/train/probe_v2
epochs: 20
steps_per_epoch: 25
save_every_steps: 0
log_every: 5
optimizer:
  lr: 1.0e-4
retrieval:
  max_cached: null
  select_by: auc
data:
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
