# Stage 4 of config/train.yaml: the fine matcher (model/fine.py, not the paper) on top of stage 3's coarse
# network: only its tensors train; the backbone, encoder and decoder stay as the coarse network left them. The
# paper-loss weights are the mean of its exports at steps 5,000-10,000.
# Why: the superpoints (4.8 m grid) lean with the sensor's view, so poses from them alone stop near 0.6 m; the
# fine matcher corresponds first-stage points (0.6 m grid) of the nearly aligned pair the Registrar's passes leave.
name: ptt_cpu_fine
out_dir: runs/recipe/base
model_profile: cpu
model:
  decoder: matching
  lambda_match: 0.5
  fine: true
init_weights: runs/recipe/coarse.pt   # the fine matcher starts fresh
train_only: fine
data:
  cache_dir: runs/data
  train:   # the coarse network's drives (train split of config/splits.yaml)
    - sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003, 1004, 1005, 1006, 1007, 1008, 1009, 1010, 1011, 1012, 1013], frames: 60}
    - sim: {sensor: hdl32, seeds: [1160, 1161, 1162, 1163, 1164, 1165, 1166, 1167], frames: 60}
    - sim: {sensor: vlp16, seeds: [1190, 1191, 1192, 1193], frames: 60}
    - sim: {sensor: os1-64, seeds: [1210, 1211, 1212, 1213], frames: 60}
    - sim: {sensor: os1-128, seeds: [1230, 1231, 1232], frames: 60}
    - sim: {sensor: os0-128, seeds: [1250, 1251, 1252], frames: 60}
  val:
    - sim: {sensor: hdl64, seeds: [2000], frames: 80}
    - sim: {sensor: hdl32, seeds: [2008], frames: 80}
  min_offset: 1
  max_offset: 20
  global_prob: 0.0
  # every pair arrives nearly aligned, as after the coarse passes (errors there: about 0.6 m and 0.5 deg, some
  # up to 2 m)
  prealign_prob: 1.0
  prealign_m: 1.5
  prealign_deg: 2.0
  pair_yaw_deg: 0.0
  val_offset: 10
  val_pairs: 24
steps: 10314
lr: 0.0005   # a small fresh head; the coarse network's 1e-4 is for the whole network
weight_decay: 0.0001
halve_every: 10000
checkpoint_minutes: 4
val_every: 1000
keep_exports: true
log_every: 20
workers: 1
threads: 1
seed: 0
device: cpu
