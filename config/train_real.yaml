# Real + simulated pairs: the paper-loss network fine-tuned on the training parts of the real recordings (labelled
# with `ptt label`, config/splits.yaml `real:`) mixed with simulated drives. Label first, then train:
#   for s in hdl64_city lidar128_drive hdl32_campus; do ptt label ../shared/data/real/$s --out runs/labels/$s; done
#   ptt train --config config/train_real.yaml [--resume]
# Headings: pairs turn at most 20 deg against each other; the Registrar's heading search covers the rest.
name: ptt_real
out_dir: runs/ptt_real
model_profile: cpu
model:
  decoder: matching
  lambda_match: 0.5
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
    - {sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003, 1004, 1005, 1006, 1007, 1008, 1009, 1010, 1011, 1012, 1013], frames: 60}, weight: 0.2}
    - {sim: {sensor: hdl32, seeds: [1160, 1161, 1162, 1163, 1164, 1165, 1166, 1167], frames: 60}, weight: 0.15}
    - {sim: {sensor: os1-128, seeds: [1230, 1231, 1232], frames: 60}, weight: 0.1}
    - {sim: {sensor: vlp16, seeds: [1190, 1191, 1192, 1193], frames: 60}, weight: 0.05}
  val:      # the real validation parts: labelled pairs at least 10 m apart
    - {kitti: runs/labels/hdl64_city, scans: [68, 101]}
    - {kitti: runs/labels/lidar128_drive, scans: [59, 87]}
    - {kitti: runs/labels/hdl32_campus, scans: [65, 96]}
  min_offset: 1
  max_offset: 20
  # half the sources moved by a random motion (up to 10 m, 5 deg tilt, 20 deg yaw), and 30 % of the others moved
  # into the target's frame up to a small error: where the sensors stand must not tell the network how they moved
  # (on real pairs 10 m apart it matched patterns fixed to the sensor, such as the ground rings)
  global_prob: 0.5
  prealign_prob: 0.3
  yaw_deg: 20.0
  pair_yaw_deg: 0.0
  val_pairs: 24
steps: 200000
lr: 0.0001
weight_decay: 0.0001
halve_every: 40000
checkpoint_minutes: 4
val_every: 500
keep_exports: true
log_every: 20
workers: 1
threads: 1   # main process; the data worker takes the other core
seed: 0
device: cpu
