# Stage 1 of config/train.yaml, from scratch: the coarse network with the offsets decoder (each superpoint's
# correspondence as an offset from it; the paper's absolute coordinates stayed at identity-level error for 3000
# steps on 2 cores), simulated drives of several sensors. Simulated sequences are generated once into cache_dir.
name: ptt_cpu_offsets
out_dir: runs/recipe/offsets
model_profile: cpu
model:
  decoder: offsets
data:
  cache_dir: runs/data
  train:   # seeds from the train split of config/splits.yaml; many short drives for scene variety
    - sim: {sensor: hdl64, seeds: [1000, 1001, 1002, 1003, 1004, 1005, 1006, 1007, 1008, 1009, 1010, 1011, 1012, 1013], frames: 60}
    - sim: {sensor: hdl32, seeds: [1160, 1161, 1162, 1163, 1164, 1165, 1166, 1167], frames: 60}
    - sim: {sensor: vlp16, seeds: [1190, 1191, 1192, 1193], frames: 60}
    - sim: {sensor: os1-64, seeds: [1210, 1211, 1212, 1213], frames: 60}
    - sim: {sensor: os1-128, seeds: [1230, 1231, 1232], frames: 60}
    - sim: {sensor: os0-128, seeds: [1250, 1251, 1252], frames: 60}
  val:     # seeds from the val split
    - sim: {sensor: hdl64, seeds: [2000], frames: 80}
    - sim: {sensor: hdl32, seeds: [2008], frames: 80}
  min_offset: 1
  max_offset: 12
  # mostly odometry-like pairs in the vehicle frame (x forward): learning full yaw invariance from scratch did not
  # progress in 2000 steps on 2 cores; a few global pairs keep the large-motion case in view
  global_prob: 0.15
  pair_yaw_deg: 0.0
  val_offset: 10
  val_pairs: 24
steps: 5474
lr: 0.0003   # the paper uses 1e-4 for ~100x more steps than 2 CPU cores allow
weight_decay: 0.0001
halve_every: 40000
checkpoint_minutes: 4
val_every: 500
log_every: 20
workers: 1
threads: 1   # main process; the data worker takes the other core (2 threads with a busy worker spin-wait)
seed: 0
device: cpu
