# The generalization suite, small (see generalization.yaml): two held-out sequences that together
# hold every kind of held-out factor, rendered at 128 azimuths, a few pairs and every 10th scan, and
# the real KITTI loop pairs. Under a minute on 2 CPU cores; the numbers only show that every cell
# runs (LCR-Net sees far sparser scans than it was trained on).
description: "Generalization (small): held-out sensor x world x revisit columns and the KITTI pairs"
kind: suite
output_dir: outputs/experiments/generalization_small
overrides: [dataset.azimuths=128]
axes:
  sequence:
    rand-heldout-14: [dataset.preset=rand-heldout-14]   # 28 beams, suburb, reverse revisit + 101° blind
    rand-heldout-16: [dataset.preset=rand-heldout-16]   # 24 beams, yard, same-direction revisit
parts:
  registration:
    base: registration_sim
    overrides: [protocol=loop, eval.stride=5, eval.max_pairs=3]
    axes:
      method:
        lcrnet_lgr: [registration=lcrnet_lgr]
        lcrnet_ransac: [registration=lcrnet_ransac]
        lcrnet_lgr_fine: [registration=lcrnet_lgr_fine]
        fpfh_ransac: [registration=fpfh_ransac]
        sc_icp: [registration=sc_icp]
  retrieval:
    base: retrieval_sim
    # every 10th scan: the 20 most recent (20 s) excluded, as the paper's 100 frames at 10 Hz are 10 s
    overrides: [eval.stride=10, eval.exclude_recent=20]
    axes:
      method:
        lcrnet: [retrieval=lcrnet]
        scan_context: [retrieval=scan_context]
kitti: auto
targets:
  - {kind: registration, method: lcrnet_lgr, versus: fpfh_ransac}
  - {kind: retrieval, method: lcrnet, versus: scan_context}
