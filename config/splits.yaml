# Simulated KITTI-like benchmark recipe (read by ptt_ros.data.splits.load_splits).
# A simulated scene (route, terrain, buildings, trees, cars) is fixed by its seed, so splits use disjoint seed
# ranges and no scene appears in two splits. Seed ranges are inclusive: [first, last].
# Mostly HDL-64E (the KITTI sensor) with the other sensor models mixed into training for robustness.
frames: 200            # scans per sequence at 10 Hz
splits:
  train:
    - {sensor: hdl64, seeds: [1000, 1159]}
    - {sensor: hdl32, seeds: [1160, 1189]}
    - {sensor: vlp16, seeds: [1190, 1209]}
    - {sensor: os1-64, seeds: [1210, 1229]}
    - {sensor: os1-128, seeds: [1230, 1249]}
    - {sensor: os0-128, seeds: [1250, 1259]}
    - {sensor: hdl64, seeds: [1260, 1279], styles: [walls, highway]}   # extra feature-poor stretches
  val:
    - {sensor: hdl64, seeds: [2000, 2007]}
    - {sensor: hdl32, seeds: [2008, 2011]}
  test:
    - {sensor: hdl64, seeds: [3000, 3009]}
    - {sensor: hdl32, seeds: [3010, 3013]}
    - {sensor: os1-128, seeds: [3014, 3015]}
# Pair protocols: training uses consecutive pairs k frames apart; val/test follow the paper's KITTI protocol
# (pairs at least 10 m apart, ground truth refined by GICP is optional for simulated data: its poses are exact).
pairs:
  train: {offsets: [1, 2, 3, 5, 10]}
  val: {min_distance: 10.0}
  test: {min_distance: 10.0}
# Real recordings (../shared/data/real, labelled with `ptt label`; see real_splits in ptt_ros/data/splits.py):
# the last third of each sequence validates, the scans up to 5 m of path before it train, the gap between is
# unused. balm_realworld and velodyne32_pair are validation data whole. Scan ranges are inclusive: [first, last].
real:
  hdl64_city: {train: [0, 55], val: [68, 101]}
  lidar128_drive: {train: [0, 53], val: [59, 87]}
  hdl32_campus: {train: [0, 52], val: [65, 96]}
