# Stage 2 of the shipped weights/lcrnet_sim.pt: the global head in closed form (as sim_small_probe_white) on the
# frozen sim_random_ft backbone. NetVLAD clusters are k-means centroids of the cached encoder features
# of the 64 rand-train sequences at stride 12; the projection is the PCA whitening of their VLAD
# vectors plus one copy of each at a random yaw. Epoch 0 is the whole run; validation AUC on the four
# rand-val sequences. Neither touches a held-out factor (settings_from_config refuses rand-heldout-*).
#   lcr train sim_random_probe init=weights/lcrnet_sim.pt   # the shipped head, from its own backbone
defaults:
  - sim_random
strategy: linear_probe
output_dir: outputs/train/sim_random_probe
init: null
epochs: 0
save_every_steps: 0
retrieval:
  reset_head: true
  whiten: true
  whiten_yaw_copies: 1
  select_by: auc
data:
  train:
    - {preset: rand-train-0..63, stride: 12}  # rand-train-0 ... rand-train-63
  val:
    - {preset: rand-val-0, stride: 12}
    - {preset: rand-val-1, stride: 12}
    - {preset: rand-val-2, stride: 12}
    - {preset: rand-val-3, stride: 12}
