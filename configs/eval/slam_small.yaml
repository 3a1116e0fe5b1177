# A few-minute SLAM comparison on sim-demo (two short laps): kiss_icp with and without loop closing.
defaults:
  - slam_sim
output_dir: outputs/eval/slam_small
dataset:
  preset: sim-demo
slam_configs: [kiss_icp, kiss_icp_sc_icp]
slam_overrides: [system.progress=false, system.checkpoint_every=0, system.mode=sync, loop_closing.exclude_recent=20]
