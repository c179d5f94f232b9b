# weights/ptt_attention.pt taught rooms and solid-state views: its own losses (config/train_attention_joint.yaml)
# with half the pairs from simulated indoor walks (office and warehouse, the Mid-70 rosette above all), each shown
# in the units of the scale the Registrar registers it at (`at_scale`), and the other half from the street data it
# was trained on; every target held to the shipped weights' stage 2 and 3 features (lambda_hold). Indoor seeds
# 8000-8099: no split or bench uses them (bench/indoor_sets.py: validation 9100-9105, test 9000-9005).
#   ptt train --config config/train_local_indoor.yaml [--resume]
# Its exports are measured with bench/indoor_sets.py --split val --weights EXPORT (and the street validation parts).
name: ptt_local_indoor
out_dir: runs/ptt_local_indoor
model_profile: cpu
model:
  decoder: matching
  positional: geometric
  lambda_match: 0.5
  lambda_attention: 2.0
  lambda_corr: 0.1
  lambda_local: 5.0
  local_stages: [2, 3]
  fine: true
init_weights: weights/ptt_attention.pt
hold_weights: weights/ptt_attention.pt
lambda_hold: 20.0
data:
  cache_dir: runs/data
  train:
    - {sim: {sensor: mid70, scene: office, seeds: [8000, 8001, 8002, 8003, 8004, 8005], frames: 120}, weight: 0.2, at_scale: true}
    - {sim: {sensor: mid70, scene: warehouse, seeds: [8010, 8011, 8012, 8013], frames: 120}, weight: 0.1, at_scale: true}
    - {sim: {sensor: os0-128, scene: office, seeds: [8020, 8021], frames: 120}, weight: 0.05, at_scale: true}
    - {sim: {sensor: vlp16, scene: office, seeds: [8030], frames: 120}, weight: 0.05, at_scale: true}
    - {sim: {sensor: vlp16, scene: warehouse, seeds: [8040], frames: 120}, weight: 0.05, at_scale: true}
    - {sim: {sensor: os0-128, scene: warehouse, seeds: [8050], frames: 120}, weight: 0.05, at_scale: true}
    - {kitti: runs/labels/hdl64_city, scans: [0, 55], weight: 0.15}
    - {kitti: runs/labels/lidar128_drive, scans: [0, 53], weight: 0.15}
    - {sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003, 1004, 1005], frames: 60}, weight: 0.1}
    - {sim: {sensor: hdl32, seeds: [1160, 1161, 1162], frames: 60}, weight: 0.05}
    - {sim: {sensor: os1-64, seeds: [1210, 1211], frames: 60}, weight: 0.05}
  val:      # the real validation parts: labelled pairs at least 10 m apart, every other one turned by any yaw
    - {kitti: runs/labels/hdl64_city, scans: [68, 101]}
    - {kitti: runs/labels/lidar128_drive, scans: [59, 87]}
    - {kitti: runs/labels/hdl32_campus, scans: [65, 96]}
  min_offset: 1
  max_offset: 20
  global_prob: 0.7
  yaw_deg: 180.0
  pair_yaw_deg: 0.0
  range_cut_prob: 0.3
  range_cut_m: [25.0, 80.0]
  val_pairs: 36
steps: 200000
lr: 0.0001
weight_decay: 0.0001
halve_every: 20000
checkpoint_minutes: 4
val_every: 500
keep_exports: true
log_every: 20
workers: 1
threads: 1
seed: 5
device: cpu
