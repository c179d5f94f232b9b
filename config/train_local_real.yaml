# The shipped weights (train_local_hold) trained further on real labelled pairs beside the simulated drives: the
# training parts of hdl64_city and lidar128_drive (config/splits.yaml `real:`), sources turned by any yaw, every
# target held to the train_local_far weights' features. hdl32_campus stays out of training whole: its training part
# is the real test set no weights saw and nothing was chosen on.
# Label first (config/train_real.yaml's header), then:
#   ptt train --config config/train_local_real.yaml [--resume]
name: ptt_local_real
out_dir: runs/ptt_local_real
model_profile: cpu
model:
  decoder: matching
  lambda_match: 0.5
  lambda_local: 5.0
  lambda_corr: 0.1   # the decoder's L1 on sources turned by any yaw is large and says little to the backbone
  local_stages: [2, 3]
  fine: true          # the fine matcher's tensors come with init_weights and stay as they are (not trained here)
init_weights: training_state/ptt_local_hold_avg.pt   # train_local_hold's weights (the mean of its steps 800-1,600)
hold_weights: training_state/ptt_local_far_avg.pt   # the teacher: what it matches far apart, the jumps need
lambda_hold: 40.0   # 10 let the features drift from the teacher's: fewer far pairs right (weights/MODEL_CARD.md)
data:
  cache_dir: runs/data
  train:
    # 40 % real: labelled pairs 0-20 m apart of two recordings' training parts
    - {kitti: runs/labels/hdl64_city, scans: [0, 55], weight: 0.2}
    - {kitti: runs/labels/lidar128_drive, scans: [0, 53], weight: 0.2}
    # 60 % simulated drives of the train split of config/splits.yaml
    - {sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003, 1004, 1005], frames: 60}, weight: 0.2}
    - {sim: {sensor: hdl32, seeds: [1160, 1161, 1162], frames: 60}, weight: 0.15}
    - {sim: {sensor: os1-64, seeds: [1210, 1211], frames: 60}, weight: 0.1}
    - {sim: {sensor: os1-128, seeds: [1230, 1231], frames: 60}, weight: 0.1}
    - {sim: {sensor: os0-128, seeds: [1250], frames: 60}, weight: 0.025}
    - {sim: {sensor: vlp16, seeds: [1190], frames: 60}, weight: 0.025}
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
steps: 200000
lr: 0.0001
weight_decay: 0.0001
halve_every: 40000
checkpoint_minutes: 4
val_every: 400
keep_exports: true
log_every: 20
workers: 1
threads: 1   # main process; the data worker takes the other core
seed: 2
device: cpu
