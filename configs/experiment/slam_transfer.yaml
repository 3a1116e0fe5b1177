description: "Transfer: front-ends x loop closing on our presets rendered with other sensors, reversed revisits and tunnels (APE)"
kind: slam
base: slam_sim
output_dir: outputs/experiments/slam_transfer
# Every cell: one SLAM config on one sequence, 64 x 1024 rays for the presets' own sensors.
overrides: [dataset.azimuths=1024]
axes:
  front_end:
    kiss_icp: ["slam_overrides=[system.progress=false, system.checkpoint_every=0, system.mode=sync, odometry=kiss_icp]"]
    aloam: ["slam_overrides=[system.progress=false, system.checkpoint_every=0, system.mode=sync, odometry=aloam]"]
    floam: ["slam_overrides=[system.progress=false, system.checkpoint_every=0, system.mode=sync, odometry=floam]"]
  loop_closing:
    sc_icp: ["slam_configs=[aloam_sc_icp]"]
    lcrnet: ["slam_configs=[aloam_lcrnet]"]
  sequence:
    # same-direction revisits (outer loop, then an inner loop sharing streets)
    town00-64b: [dataset.preset=sim-town-00]
    town00-32b-blind70: [dataset.preset=sim-town-00, dataset.sensor=hdl32, "dataset.sensor_params={blind_sector_deg: 70.0}"]
    town00-16b: [dataset.preset=sim-town-00, dataset.sensor=hdl32, "dataset.sensor_params={elevations_deg: [15.0, 13.0, 11.0, 9.0, 7.0, 5.0, 3.0, 1.0, -1.0, -3.0, -5.0, -7.0, -9.0, -11.0, -13.0, -15.0]}"]
    # the second lap reversed (with a lane offset)
    town01-reversed-64b: [dataset.preset=sim-town-01]
    town01-reversed-32b-blind70: [dataset.preset=sim-town-01, dataset.sensor=hdl32, "dataset.sensor_params={blind_sector_deg: 70.0}"]
    town01-reversed-16b: [dataset.preset=sim-town-01, dataset.sensor=hdl32, "dataset.sensor_params={elevations_deg: [15.0, 13.0, 11.0, 9.0, 7.0, 5.0, 3.0, 1.0, -1.0, -3.0, -5.0, -7.0, -9.0, -11.0, -13.0, -15.0]}"]
    # a featureless tunnel on a country road; the same loop with an HDL-32E, a 70 degree blind sector and motion distortion
    tunnel02-64b: [dataset.preset=sim-tunnel-02]
    tunnel01-32b-blind70: [dataset.preset=sim-tunnel-01]
    # a randomized held-out sequence (never trained on, never calibrated on): 40 beams, +-18.5 deg, a
    # 68 deg blind sector, a suburb, the revisit reversed, 1.3 m between scans, two stops
    rand-heldout-10-40b: [dataset.preset=rand-heldout-10]
# odometry_ape_rmse: the front-end's own chain in the same run (loop closing leaves it alone), the
# reference of the target: loop closing APE <= 1/4 of it or <= 0.5 m
metrics: [ape_rmse, odometry_ape_rmse, rpe_rmse, loops_accepted, loops_false, hz]
workers: 2
