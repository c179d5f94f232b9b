# The overlap scores alone: the encoder and decoder trained on the overlap loss only (every other loss off), the
# backbone frozen (train_only: attention), from the shipped weights; most pairs from the real training parts, the
# source turned by at most 45 deg (the residual of the Registrar's heading starts). best.pt is chosen by the
# validation's val_overlap_auc; what the 'overlap' hypothesis makes of them: bench/attention_features.py --weights W:
#   ptt train --config config/train_attention_overlap.yaml [--resume]
name: ptt_attention_overlap
out_dir: runs/ptt_attention_overlap
model_profile: cpu
model:
  decoder: matching
  positional: geometric
  lambda_match: 0.0
  lambda_attention: 0.0
  lambda_corr: 0.0
  lambda_feat: 0.0
  local_stages: [2, 3]
  fine: true
init_weights: weights/ptt_attention.pt
train_only: attention
data:
  cache_dir: runs/data
  train:
    - {kitti: runs/labels/hdl64_city, scans: [0, 55], weight: 0.35}
    - {kitti: runs/labels/lidar128_drive, scans: [0, 53], weight: 0.35}
    - {sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003, 1004, 1005], frames: 60}, weight: 0.15}
    - {sim: {sensor: hdl32, seeds: [1160, 1161, 1162], frames: 60}, weight: 0.15}
  val:      # the real validation parts: labelled pairs at least 10 m apart, every other one turned by any yaw
    - {kitti: runs/labels/hdl64_city, scans: [68, 101]}
    - {kitti: runs/labels/lidar128_drive, scans: [59, 87]}
    - {kitti: runs/labels/hdl32_campus, scans: [65, 96]}
  min_offset: 1
  max_offset: 50
  global_prob: 0.7
  yaw_deg: 45.0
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
keep_exports: true   # runs/ptt_attention_stage/exports/step<N>.pt: what bench/attention_features.py measures
log_every: 20
workers: 1
threads: 1
seed: 3
device: cpu
