# Stage 2 in closed form (session 10, the shipped head; not in the paper): the session-5 probe's data,
# validation seeds and selection (sim_small_probe_v2), but no triplet steps. The NetVLAD clusters are
# k-means centroids of the cached training features, as every probe starts, and the projection is the
# PCA whitening of the VLAD vectors of all 1,828 cached training scans plus one copy of each at a
# random yaw (retrieval.whiten, retrieval.whiten_yaw_copies). Epoch 0 is the whole run.
# It starts from the shipped file with the head drawn afresh (retrieval.reset_head): the backbone
# tensors are stage 1's either way. weights/MODEL_CARD.md, session 10.
defaults:
  - sim_small_probe_v2
output_dir: outputs/train/probe_white
init: weights/lcrnet_sim.pt
epochs: 0
retrieval:
  reset_head: true
  whiten: true
  whiten_yaw_copies: 1
