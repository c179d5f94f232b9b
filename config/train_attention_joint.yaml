# The attention and the backbone trained together: config/train_attention.yaml's run continued from its step-7,000
# export with every tensor trained at half its rate, so that the backbone's superpoint features, which the encoder
# conditions, learn to match turned sources too (InfoNCE on stages 2 and 3, lambda_local) while every target, in its
# sensor's heading, is held to weights/ptt_cpu.pt's features (lambda_hold) that the local hypothesis relies on.
# Same data and labels as config/train_attention.yaml:
#   ptt train --config config/train_attention_joint.yaml [--resume]
# (its start: runs/ptt_attention/exports/step7000.pt, or `ptt train --config config/train_attention.yaml` to 7,000)
name: ptt_attention_joint
out_dir: runs/ptt_attention_joint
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
init_weights: runs/ptt_attention/exports/step7000.pt
hold_weights: weights/ptt_cpu.pt   # the teacher: stage 6 of the recipe
lambda_hold: 40.0
data:
  cache_dir: runs/data
  train:
    - {kitti: runs/labels/hdl64_city, scans: [0, 55], weight: 0.2}
    - {kitti: runs/labels/lidar128_drive, scans: [0, 53], weight: 0.2}
    - {sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003, 1004, 1005], frames: 60}, weight: 0.2}
    - {sim: {sensor: hdl32, seeds: [1160, 1161, 1162], frames: 60}, weight: 0.15}
    - {sim: {sensor: os1-64, seeds: [1210, 1211], frames: 60}, weight: 0.1}
    - {sim: {sensor: os1-128, seeds: [1230, 1231], frames: 60}, weight: 0.1}
    - {sim: {sensor: os0-128, seeds: [1250], frames: 60}, weight: 0.025}
    - {sim: {sensor: vlp16, seeds: [1190], frames: 60}, weight: 0.025}
  val:      # the real validation parts: labelled pairs at least 10 m apart, every other one turned by any yaw
    - {kitti: runs/labels/hdl64_city, scans: [68, 101]}
    - {kitti: runs/labels/lidar128_drive, scans: [59, 87]}
    - {kitti: runs/labels/hdl32_campus, scans: [65, 96]}
  min_offset: 1
  max_offset: 50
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
val_every: 1000
keep_exports: true   # runs/ptt_attention_joint/exports/step<N>.pt: what bench/attention_features.py measures
log_every: 20
workers: 1
threads: 1
seed: 3
device: cpu
