# Session-9 stage 2 experiment (not the shipped head): the session-5 probe (sim_small_probe_v2: same
# six training sequences, validation seeds and selection by the mean validation AUC) plus two
# changes that are not in the paper:
# - loss.batch_triplet: every anchor's hardest positive against every anchor's hardest negative of
#   the step, besides the paper's lazy triplet: retrieval thresholds one distance for all queries;
# - retrieval.ema: the head validated and saved is a moving average of its weights (decay 0.96 a
#   step, about one epoch of 25 steps), which moved the validation AUC less from epoch to epoch.
# It starts from the shipped file with the head drawn afresh (retrieval.reset_head), since stage 1's
# best.pt is not shipped; the backbone tensors are stage 1's either way. It had the best validation
# AUC of the session's variants, and held-out AUC and F1max above Scan Context's in 2 of 4 sequences
# (the shipped head: 1), but with it aloam_lcrnet loses to aloam_sc_icp on the suburb and the tunnel
# (so does a rerun of the shipped recipe), so it is not shipped (weights/MODEL_CARD.md, session 9).
defaults:
  - sim_small_probe_v2
output_dir: outputs/train/probe_v3
init: weights/lcrnet_sim.pt
loss:
  batch_triplet: 1.0
retrieval:
  reset_head: true
  ema: 0.96
