# Stage 1a of the shipped weights/lcrnet_sim.pt (sim_random_ft continues it): the `small` model on simulator data, sized for a
# ~1 h run on one thread of a shared 2-core CPU. Departures from the paper's recipe, for that
# budget: scans cropped to 50 m, epochs of 40 pairs (checkpoints every 10 steps), learning rate
# 5e-4 for a run of only a few hundred steps (not compared with 1e-4 here), gradients clipped at 10,
# pyramids built in one data-loader worker.
defaults:
  - base
strategy: registration
output_dir: outputs/train/sim_small
epochs: 30
steps_per_epoch: 40
save_every_steps: 10
optimizer:
  lr: 5.0e-4
  grad_clip: 10.0
data:
  max_range: 50.0
  val_pairs: 8
  num_workers: 1
