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
# sparse ground rings tilts a little at every scan: on sim-town-00 with 16 beams, odometry alone,
# -0.058 degrees of pitch a scan and a 52 m end error after 1.7 km with off; -0.0008 degrees and
# 3.3 m with full, for about 30 ms more a scan.
plane_refine: full
plane_refine_points: 1000 # map-plane rows used, an even subsample of the registration points
# Any other kiss-icp setting: {data|mapping|registration|adaptive_threshold: {key: value}}.
# initial_threshold (kiss-icp: 2 m) is the ICP kernel until the car has moved: a sequence that starts
# at 14 m/s (sim-demo) lost 22 m in its first 25 frames at 2 m, 4 m at 5 m.
settings:
  adaptive_threshold:
    initial_threshold: 5.0
