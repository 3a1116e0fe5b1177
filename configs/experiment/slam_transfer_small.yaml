description: "Transfer (small): front-ends x loop closing on sim-demo rendered with other sensors (APE)"
kind: slam
base: slam_small
output_dir: outputs/experiments/slam_transfer_small
# Low azimuths and the two short laps of sim-demo: a few minutes on 2 cores.
overrides: [dataset.azimuths=256]
axes:
  front_end:
    kiss_icp: ["slam_overrides=[system.progress=false, system.checkpoint_every=0, system.mode=sync, odometry=kiss_icp]"]
    aloam: ["slam_overrides=[system.progress=false, system.checkpoint_every=0, system.mode=sync, odometry=aloam]"]
    floam: ["slam_overrides=[system.progress=false, system.checkpoint_every=0, system.mode=sync, odometry=floam]"]
  loop_closing:
    sc_icp: ["slam_configs=[aloam_sc_icp]"]
    lcrnet: ["slam_configs=[aloam_lcrnet]"]
  sequence:
    demo-64b: []
    demo-32b-blind70: [dataset.sensor=hdl32, "dataset.sensor_params={blind_sector_deg: 70.0}"]
    demo-16b: [dataset.sensor=hdl32, "dataset.sensor_params={elevations_deg: [15.0, 13.0, 11.0, 9.0, 7.0, 5.0, 3.0, 1.0, -1.0, -3.0, -5.0, -7.0, -9.0, -11.0, -13.0, -15.0]}"]
# odometry_ape_rmse: the front-end's own chain in the same run (loop closing leaves it alone), the
# reference of the target: loop closing APE <= 1/4 of it or <= 0.5 m
metrics: [ape_rmse, odometry_ape_rmse, rpe_rmse, loops_accepted, loops_false, hz]
workers: 2
