# SLAM: APE / RPE (evo) of several SLAM configs on one sequence; each runs into
# output_dir/runs/<config>/. An entry is a name in configs/slam/, optionally followed by overrides.
defaults:
  - dataset: sim
kind: slam
method: null
sequence: null
output_dir: outputs/eval/slam_sim
dataset:
  preset: sim-town-00
  progress: false
slam_configs: [aloam, aloam_sc_icp, floam, floam_sc_icp, kiss_icp, kiss_icp_sc_icp]
# sync: every run repeatable to the last bit, and the workers of a sweep already fill the cores
slam_overrides: [system.progress=false, system.checkpoint_every=0, system.mode=sync]  # kiss_icp state cannot be pickled yet
eval:
  max_frames: null
  rpe_delta: 10
  cache_dir: null        # unused by SLAM; here so one override fits every eval kind
