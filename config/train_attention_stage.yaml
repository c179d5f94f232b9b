# The attention's stage match: what the attention hypothesis matches is the last backbone stage's superpoint
# features plus the encoder's output lifted to their width by a zero-initialised map (model.attention_match: stage),
# so that untrained it matches as the backbone's stage 3 does (the coarse matcher of the patches) and the
# overlap-weighted InfoNCE (model.lambda_attention) trains only what the cross-attention adds, beside the overlap
# loss alone (the decoder's other losses off, a low rate). The shipped weights' encoder and backbone to start from,
# the backbone frozen (train_only: attention); the data and labels of config/train_attention.yaml:
#   ptt train --config config/train_attention_stage.yaml [--resume]
name: ptt_attention_stage
out_dir: runs/ptt_attention_stage
model_profile: cpu
model:
  decoder: matching
  positional: geometric
  attention_match: stage
  lambda_match: 0.0
  lambda_attention: 2.0
  lambda_corr: 0.0
  lambda_feat: 0.0
  local_stages: [2, 3]
  fine: true
init_weights: weights/ptt_attention.pt
train_only: attention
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
lr: 0.00003
weight_decay: 0.0001
halve_every: 20000
checkpoint_minutes: 4
val_every: 1000
keep_exports: true   # runs/ptt_attention_stage/exports/step<N>.pt: what bench/attention_features.py measures
log_every: 20
workers: 1
threads: 1
seed: 3
device: cpu
