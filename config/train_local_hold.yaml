# Stage 6 of config/train.yaml, the last: stage 5's weights taught to match across headings while holding what
# they match far apart: InfoNCE on the local hypothesis' stages (2 and 3) with sources turned by any yaw, and every
# target, kept in its sensor's heading, held to stage 5's own features (hold_weights), on simulated drives alone.
# weights/ptt_cpu.pt is the mean of its exports at steps 800, 1,200 and 1,600. Validation: the real validation
# parts alone.
name: ptt_local_hold
out_dir: runs/recipe/ptt_cpu
model_profile: cpu
model:
  decoder: matching
  lambda_match: 0.5
  lambda_local: 5.0
  lambda_corr: 0.1   # the decoder's L1 on sources turned by any yaw is large and says little to the backbone
  local_stages: [2, 3]
  fine: true          # the fine matcher's tensors come with init_weights and stay as they are (not trained here)
init_weights: runs/recipe/local_far.pt
hold_weights: runs/recipe/local_far.pt   # the teacher: what it matches far apart, the jumps need
lambda_hold: 40.0   # 10 let the features drift from the teacher's: fewer far pairs right (weights/MODEL_CARD.md)
data:
  cache_dir: runs/data
  train:
    # simulated drives of the train split of config/splits.yaml
    - {sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003, 1004, 1005], frames: 60}, weight: 0.35}
    - {sim: {sensor: hdl32, seeds: [1160, 1161, 1162], frames: 60}, weight: 0.2}
    - {sim: {sensor: os1-64, seeds: [1210, 1211], frames: 60}, weight: 0.2}
    - {sim: {sensor: os1-128, seeds: [1230, 1231], frames: 60}, weight: 0.15}
    - {sim: {sensor: os0-128, seeds: [1250], frames: 60}, weight: 0.05}
    - {sim: {sensor: vlp16, seeds: [1190], frames: 60}, weight: 0.05}
  val:      # real labelled pairs at least 10 m apart on the validation parts, every other one turned by any yaw
    - {kitti: runs/labels/hdl64_city, scans: [68, 101]}
    - {kitti: runs/labels/lidar128_drive, scans: [59, 87]}
    - {kitti: runs/labels/hdl32_campus, scans: [65, 96]}
  min_offset: 6
  max_offset: 36
  # 70 % of the sources turned by a yaw uniform in +-180 deg (tilt up to 5 deg, shift up to 10 m); point dropout
  # up to 20 % a scan; 30 % of the scans cut at 25-80 m
  global_prob: 0.7
  yaw_deg: 180.0
  prealign_prob: 0.0
  pair_yaw_deg: 0.0   # targets stay in their sensor's heading, where the teacher's features match
  range_cut_prob: 0.3
  range_cut_m: [25.0, 80.0]
  val_pairs: 48
steps: 2140
lr: 0.0001
weight_decay: 0.0001
halve_every: 40000
checkpoint_minutes: 4
val_every: 400
keep_exports: true
log_every: 20
workers: 1
threads: 1   # main process; the data worker takes the other core
seed: 1
device: cpu
