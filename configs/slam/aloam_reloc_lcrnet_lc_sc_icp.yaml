# Ablation: A-LOAM + LCR-Net relocalization, loop closing with Scan Context + ICP instead of LCR-Net.
defaults:
  - base
  - odometry: aloam
  - retrieval: scan_context
  - registration: sc_icp
  - retrieval@relocalization.retrieval: lcrnet
  - registration@relocalization.registration: lcrnet_lgr
output_dir: outputs/aloam_reloc_lcrnet_lc_sc_icp
relocalization:
  enabled: true
  rho_r: 0.42           # LCR-Net registered as in aloam_lcrnet.yaml (ICP polish, fitness score)
  rho_s: 2.0            # loose, as in aloam_lcrnet.yaml (the whitened head's distances)
  max_degeneracy: 0.05
  registration:
    icp_refine: [3.0, 1.5, 1.0, 0.5]
    icp_refine_voxel: 0.4
    score: fitness
    # The paper's LGR (one hypothesis per patch pair, Kabsch refinement): the SLAM figures in the
    # docs were measured with it, and the polish sets the accuracy here.
    patch_pairs: 0
    refine: point_to_point
