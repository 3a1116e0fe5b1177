# Generalization to what training never saw: the held-out split of lcr_core/data/sim/randomized.py
# (sensors of 24-40 beams, the yard world, reverse revisits seen with a blind sector) and the real
# KITTI loop pairs. `lcr sweep generalization` runs a registration and a retrieval matrix over the
# same columns and writes one table (lcr_core/experiments/suite.py); generalization_small.yaml is
# the quick version the tests run.
#
# Columns: rand-heldout-<seed> draws its factors from its seed (they cannot be chosen), so these
# seeds are picked to hold every held-out sensor family (24, 28, 32, 36 and 40 beams), the yard world
# twice, reverse + blind-sector revisits alone (seed 7, a 64-beam sensor) and with a held-out sensor,
# and held-out sensors in ordinary worlds (town, suburb). Each column is labelled in the table from the
# generator itself.
#
# Runtime: about 50 min of CPU time, so 25-30 min with workers=2 on two free cores, and ~3 GB of
# rendered scans in cache/sim. Measured on 2 busy cores, per pair: lcrnet_lgr 0.41 s, lcrnet_ransac
# 0.80, lcrnet_lgr_fine 0.78, fpfh_ransac 0.75, sc_icp 0.18 on rand-heldout-0 (19.5k points a scan),
# about twice that on rand-heldout-7 (50k points); retrieval over rand-heldout-0's 651 scans: lcrnet
# 62 s (84 ms a descriptor), scan_context 15 s with the ground-truth overlaps; rendering 26 s
# (rand-heldout-0) to 65 s (rand-heldout-7) a sequence. Registration is ~30 of the 50 minutes.
description: "Generalization: held-out sensor x world x revisit columns and the real KITTI loop pairs"
kind: suite
output_dir: outputs/experiments/generalization
axes:
  sequence:
    rand-heldout-0: [dataset.preset=rand-heldout-0]     # 32 beams, town, inner revisit + 77° blind
    rand-heldout-5: [dataset.preset=rand-heldout-5]     # 36 beams, yard, inner revisit + 55° blind
    rand-heldout-7: [dataset.preset=rand-heldout-7]     # 64 beams, campus, reverse revisit + 109° blind
    rand-heldout-10: [dataset.preset=rand-heldout-10]   # 40 beams, suburb, reverse revisit + 68° blind
    rand-heldout-14: [dataset.preset=rand-heldout-14]   # 28 beams, suburb, reverse revisit + 101° blind
    rand-heldout-16: [dataset.preset=rand-heldout-16]   # 24 beams, yard, same-direction revisit + 13° blind
parts:
  registration:
    base: registration_sim
    # the paper's closed-loop pairs (< 4 m, > 50 s apart), from the identity; 100 drawn per column
    overrides: [protocol=loop, eval.max_pairs=100]
    axes:
      method:
        lcrnet_lgr: [registration=lcrnet_lgr]
        lcrnet_ransac: [registration=lcrnet_ransac]
        lcrnet_lgr_fine: [registration=lcrnet_lgr_fine]
        fpfh_ransac: [registration=fpfh_ransac]
        sc_icp: [registration=sc_icp]
  retrieval:
    base: retrieval_sim
    # every 2nd scan: the 50 most recent (10 s, the paper's 100 frames at 10 Hz) excluded
    overrides: [eval.stride=2, eval.exclude_recent=50]
    axes:
      method:
        lcrnet: [retrieval=lcrnet]
        scan_context: [retrieval=scan_context]
kitti: auto
targets:
  - {kind: registration, method: lcrnet_lgr, versus: fpfh_ransac}
  - {kind: retrieval, method: lcrnet, versus: scan_context}
workers: 2
