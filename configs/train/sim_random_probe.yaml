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
    - {preset: rand-train-0, stride: 12}
    - {preset: rand-train-1, stride: 12}
    - {preset: rand-train-2, stride: 12}
    - {preset: rand-train-3, stride: 12}
    - {preset: rand-train-4, stride: 12}
    - {preset: rand-train-5, stride: 12}
    - {preset: rand-train-6, stride: 12}
    - {preset: rand-train-7, stride: 12}
    - {preset: rand-train-8, stride: 12}
    - {preset: rand-train-9, stride: 12}
    - {preset: rand-train-10, stride: 12}
    - {preset: rand-train-11, stride: 12}
    - {preset: rand-train-12, stride: 12}
    - {preset: rand-train-13, stride: 12}
    - {preset: rand-train-14, stride: 12}
    - {preset: rand-train-15, stride: 12}
    - {preset: rand-train-16, stride: 12}
    - {preset: rand-train-17, stride: 12}
    - {preset: rand-train-18, stride: 12}
    - {preset: rand-train-19, stride: 12}
    - {preset: rand-train-20, stride: 12}
    - {preset: rand-train-21, stride: 12}
    - {preset: rand-train-22, stride: 12}
    - {preset: rand-train-23, stride: 12}
    - {preset: rand-train-24, stride: 12}
    - {preset: rand-train-25, stride: 12}
    - {preset: rand-train-26, stride: 12}
    - {preset: rand-train-27, stride: 12}
    - {preset: rand-train-28, stride: 12}
    - {preset: rand-train-29, stride: 12}
    - {preset: rand-train-30, stride: 12}
    - {preset: rand-train-31, stride: 12}
    - {preset: rand-train-32, stride: 12}
    - {preset: rand-train-33, stride: 12}
    - {preset: rand-train-34, stride: 12}
    - {preset: rand-train-35, stride: 12}
    - {preset: rand-train-36, stride: 12}
    - {preset: rand-train-37, stride: 12}
    - {preset: rand-train-38, stride: 12}
    - {preset: rand-train-39, stride: 12}
    - {preset: rand-train-40, stride: 12}
    - {preset: rand-train-41, stride: 12}
    - {preset: rand-train-42, stride: 12}
    - {preset: rand-train-43, stride: 12}
    - {preset: rand-train-44, stride: 12}
    - {preset: rand-train-45, stride: 12}
    - {preset: rand-train-46, stride: 12}
    - {preset: rand-train-47, stride: 12}
    - {preset: rand-train-48, stride: 12}
    - {preset: rand-train-49, stride: 12}
    - {preset: rand-train-50, stride: 12}
    - {preset: rand-train-51, stride: 12}
    - {preset: rand-train-52, stride: 12}
    - {preset: rand-train-53, stride: 12}
    - {preset: rand-train-54, stride: 12}
    - {preset: rand-train-55, stride: 12}
    - {preset: rand-train-56, stride: 12}
    - {preset: rand-train-57, stride: 12}
    - {preset: rand-train-58, stride: 12}
    - {preset: rand-train-59, stride: 12}
    - {preset: rand-train-60, stride: 12}
    - {preset: rand-train-61, stride: 12}
    - {preset: rand-train-62, stride: 12}
    - {preset: rand-train-63, stride: 12}
  val:
    - {preset: rand-val-0, stride: 12}
    - {preset: rand-val-1, stride: 12}
    - {preset: rand-val-2, stride: 12}
    - {preset: rand-val-3, stride: 12}
