# kiss-icp (the package) with degeneracy from its final alignment.
name: kiss_icp
max_range: 100.0
min_range: 0.0
voxel_size: null          # null: max_range / 100 (kiss-icp's rule)
max_points_per_voxel: 20
deskew: false             # scans carry no per-point times; true derives them from the azimuth
max_threads: 0            # 0: kiss-icp picks
degeneracy_threshold: 0.05
degeneracy_points: 1024   # registration points used as point-to-plane rows (an even subsample)
normal_neighbours: 7
odometry_sigma: 0.05      # metres, a fully constrained axis of one relative motion
weak_axis_sigma: 1.0      # metres added along the weak axis of a degenerate scan
min_points: 50
# A degenerated scan moves along its weak axis at the last well-constrained speed (as aloam and floam
# do). kiss-icp itself stalls in a featureless tunnel, on both laps alike, so the laps still meet and
# loop closing cannot see the 130 m each lap lacks: kiss_icp_sc_icp on sim-tunnel-02 (never trained
# or calibrated on) 31.6 m APE with false, 4.6 m with true.
constrain_weak_axis: true
# A few point-to-plane steps against kiss-icp's local map after its point-to-point alignment: full
# (all six axes), rpz (roll, pitch, height) or off (kiss-icp's own poses). Point-to-point ICP on
# ground rings, which move with the car, tilts a little and falls short at every scan: odometry APE
# over the 1.7 km of sim-town-00, 20 m with off and 0.036 m with full at 64 beams, 10.7 m and
# 0.34 m at 16 beams (lcr sweep slam_transfer), for about 3 ms more a scan (make bench: 11.0
# against 8.3 ms on 64 x 1024 scans).
# The refinement's kernel was chosen on sim-town-00's first scans: that town is its tuning data; on
# sim-town-01 (held out for it) the odometry APE is 0.27-0.36 m, where off gave 13.6-24.4 m.
plane_refine: full
plane_refine_points: 1000 # map-plane rows used, an even subsample of the registration points
# Any other kiss-icp setting: {data|mapping|registration|adaptive_threshold: {key: value}}.
# initial_threshold (kiss-icp: 2 m) is the ICP kernel until the car has moved: a sequence that starts
# at 14 m/s (sim-demo) lost 22 m in its first 25 frames at 2 m, 4 m at 5 m.
settings:
  adaptive_threshold:
    initial_threshold: 5.0
