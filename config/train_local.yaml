# The backbone trained for the Registrar's local hypothesis: an InfoNCE on backbone stage 2's features (2.4 m
# grid, model.lambda_local) next to the paper's losses, with sources turned by any yaw, on the training parts of the
# real recordings (labelled with `ptt label`, config/splits.yaml `real:`) mixed with simulated drives of all
# sensors. Checkpoints are chosen by the local hypothesis' RR on the real validation parts. Label first, then train:
#   for s in hdl64_city lidar128_drive hdl32_campus; do ptt label ../shared/data/real/$s --out runs/labels/$s; done
#   ptt train --config config/train_local.yaml [--resume]
name: ptt_local
out_dir: runs/ptt_local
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
    # half the pairs real: labelled pairs 0-20 m apart from the first part of each recording
    - {kitti: runs/labels/hdl64_city, scans: [0, 55], weight: 0.1667}
    - {kitti: runs/labels/lidar128_drive, scans: [0, 53], weight: 0.1667}
    - {kitti: runs/labels/hdl32_campus, scans: [0, 52], weight: 0.1667}
    # half simulated (train split of config/splits.yaml), 1-20 frames apart (about 0-26 m)
    - {sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003], frames: 60}, weight: 0.2}
    - {sim: {sensor: hdl32, seeds: [1160, 1161], frames: 60}, weight: 0.15}
    - {sim: {sensor: os1-128, seeds: [1230], frames: 60}, weight: 0.1}
    - {sim: {sensor: vlp16, seeds: [1190], frames: 60}, weight: 0.05}
  val:      # the real validation parts: labelled pairs at least 10 m apart, every other one turned by any yaw
    - {kitti: runs/labels/hdl64_city, scans: [68, 101]}
    - {kitti: runs/labels/lidar128_drive, scans: [59, 87]}
    - {kitti: runs/labels/hdl32_campus, scans: [65, 96]}
  min_offset: 1
  max_offset: 20
  # 70 % of the sources turned by a yaw uniform in +-180 deg (tilt up to 5 deg, shift up to 10 m): the features
  # must match at any heading; point dropout up to 20 % a scan
  global_prob: 0.7
  yaw_deg: 180.0
  prealign_prob: 0.0
  pair_yaw_deg: 180.0
  val_pairs: 24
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
