description: "SLAM comparison (the paper's APE table): front-ends x loop closing, simulated sequences"
kind: slam
base: slam_sim
output_dir: outputs/experiments/slam_comparison
axes:
  front_end:
    aloam: ["slam_configs=[aloam]"]
    floam: ["slam_configs=[floam]"]
    kiss_icp: ["slam_configs=[kiss_icp]"]
  loop_closing:
    none: []
    sc_icp: ["slam_overrides=[system.progress=false, system.checkpoint_every=0, system.mode=sync, retrieval=scan_context, registration=sc_icp,
      loop_closing.enabled=true]"]
    lcrnet: ["slam_overrides=[system.progress=false, system.checkpoint_every=0, system.mode=sync, retrieval=lcrnet, registration=lcrnet_lgr,
      loop_closing.enabled=true]"]
  sequence:
    sim-town-00: [dataset.preset=sim-town-00]
    sim-tunnel-00: [dataset.preset=sim-tunnel-00]
workers: 2
