# Stage 1 on the randomized sequences of sim_random.yaml (the same 64 rand-train-* sequences,
# validation on rand-val-*, the four sensor degradations), continued from the shipped weights
# instead of from scratch: the shipped backbone already registers 64- and 32-beam scans of our
# presets, so the randomized sensors and worlds refine it in a few thousand steps where training
# from scratch needs tens of thousands. The shipped file never saw a held-out factor (24-40 beams
# other than the HDL-32E presets' 32, the yard world, reverse revisits with a blind sector), so the
# held-out split stays unseen. The global head comes along frozen; stage 2 (a probe) follows.
#
# The shipped weights/lcrnet_sim.pt holds this run's step 3,600 (epoch 8) with sim_random_probe's head.
# On two shared cores a step takes 0.75-1.2 s on an idle core and up to 5 s when other jobs share it;
# `resume_from` continues from the committed training state (step 13,000) when output_dir has none:
#   lcr train sim_random_ft resume=true
# `init` is the shipped file, which already holds this run's first 3,600 steps: to repeat the recipe
# from its start, pass the stage-1a file (sim_small's epoch 22 with its head) as init, e.g.
#   git show 110ab37:weights/lcrnet_sim.pt > stage1a.pt && lcr train sim_random_ft init=stage1a.pt
defaults:
  - sim_random
output_dir: outputs/train/sim_random_ft
init: weights/lcrnet_sim.pt
resume_from: weights/training/sim_random_ft_last.pt
optimizer:
  lr: 2.0e-4
