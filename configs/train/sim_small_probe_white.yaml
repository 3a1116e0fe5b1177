# A global head for the sim_small backbone (not in the paper; the shipped file's head is sim_random_probe's,
# the same recipe on the randomized sequences): stage 2 in closed form, on sim_small_probe's data,
# validation seeds and selection, with no triplet steps. The NetVLAD clusters are k-means centroids
# of the cached training features, as every probe starts, and the projection is the PCA whitening of
# the VLAD vectors of all 1,828 cached training scans plus one copy of each at a random yaw
# (retrieval.whiten, retrieval.whiten_yaw_copies). Epoch 0 is the whole run.
# It starts from the shipped file with the head drawn afresh (retrieval.reset_head): the backbone
# tensors are stage 1's either way, so any version of the file gives the same head.
defaults:
  - sim_small_probe
output_dir: outputs/train/probe_white
init: weights/lcrnet_sim.pt
epochs: 0
retrieval:
  reset_head: true
  whiten: true
  whiten_yaw_copies: 1
