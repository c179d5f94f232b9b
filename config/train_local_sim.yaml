# The trial beside config/train_local.yaml: the same losses and any-yaw sources on simulated drives only, to tell
# whether the local features learn headings without learning the real training streets (that run's real training
# pairs at any yaw rose to 92 % while its validation ones stayed at 33 %). Validation: the real validation parts
# and, unseen here as well, the real training parts, pooled (val_pairs pairs in all).
#   ptt train --config config/train_local_sim.yaml [--resume]
name: ptt_local_sim
out_dir: runs/ptt_local_sim
model_profile: cpu
model:
  decoder: matching
  lambda_match: 0.5
  lambda_local: 5.0
  lambda_corr: 0.1   # the decoder's L1 on sources turned by any yaw is large and says little to the backbone
  local_stages: [2]
  fine: true          # the fine matcher's tensors come with init_weights and stay as they are (not trained here)
init_weights: training_state/ptt_cpu_base.pt   # the paper-loss weights
data:
  cache_dir: runs/data
  train:
    # simulated drives of the train split of config/splits.yaml, 1-20 frames apart (about 0-26 m)
    - {sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003], frames: 60}, weight: 0.4}
    - {sim: {sensor: hdl32, seeds: [1160, 1161], frames: 60}, weight: 0.3}
    - {sim: {sensor: os1-128, seeds: [1230], frames: 60}, weight: 0.2}
    - {sim: {sensor: vlp16, seeds: [1190], frames: 60}, weight: 0.1}
  val:      # real labelled pairs at least 10 m apart, every other one turned by any yaw: validation and training parts
    - {kitti: runs/labels/hdl64_city, scans: [68, 101]}
    - {kitti: runs/labels/lidar128_drive, scans: [59, 87]}
    - {kitti: runs/labels/hdl32_campus, scans: [65, 96]}
    - {kitti: runs/labels/hdl64_city, scans: [0, 55]}
    - {kitti: runs/labels/lidar128_drive, scans: [0, 53]}
    - {kitti: runs/labels/hdl32_campus, scans: [0, 52]}
  min_offset: 1
  max_offset: 20
  # 70 % of the sources turned by a yaw uniform in +-180 deg (tilt up to 5 deg, shift up to 10 m): the features
  # must match at any heading; point dropout up to 20 % a scan
  global_prob: 0.7
  yaw_deg: 180.0
  prealign_prob: 0.0
  pair_yaw_deg: 180.0
  val_pairs: 48
steps: 200000
lr: 0.0001
weight_decay: 0.0001
halve_every: 40000
checkpoint_minutes: 4
val_every: 250
keep_exports: true
log_every: 20
workers: 1
threads: 1   # main process; the data worker takes the other core
seed: 0
device: cpu
