# Stage 2 in closed form (not in the paper): the session-5 probe's data, validation seeds and
# selection (sim_small_probe_v2), but no triplet steps. The NetVLAD clusters are k-means centroids of
# the cached training features, as every probe starts, and the projection is the PCA whitening of
# the VLAD vectors of all 1,828 cached training scans (retrieval.whiten). Epoch 0 is the whole run.
# It starts from the shipped file with the head drawn afresh (retrieval.reset_head): the backbone
# tensors are stage 1's either way.
defaults:
  - sim_small_probe_v2
output_dir: outputs/train/probe_white
init: weights/lcrnet_sim.pt
epochs: 0
retrieval:
  reset_head: true
  whiten: true
