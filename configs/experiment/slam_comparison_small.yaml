description: "SLAM comparison on sim-demo (small): front-ends x loop closing, APE / RPE"
kind: slam
base: slam_small
output_dir: outputs/experiments/slam_comparison_small
axes:
  front_end:
    aloam: ["slam_configs=[aloam]"]
    floam: ["slam_configs=[floam]"]
    kiss_icp: ["slam_configs=[kiss_icp]"]
  loop_closing:
    none: []
    sc_icp: ["slam_overrides=[system.progress=false, system.checkpoint_every=0, system.mode=sync, loop_closing.exclude_recent=20, retrieval=scan_context,
      registration=sc_icp, loop_closing.enabled=true]"]
