# The shipped CPU model (weights/ptt_cpu.pt): simulated drives of several sensors, trained on 2 CPU cores.
# `ptt train --config config/train_cpu.yaml [--resume]`; simulated sequences are generated once into cache_dir.
name: ptt_cpu
out_dir: runs/ptt_cpu
model_profile: cpu
data:
  cache_dir: runs/data
  train:
    - sim: {sensor: hdl64, seeds: [1, 2, 3, 4, 5, 6, 7, 8], frames: 120}
    - sim: {sensor: hdl32, seeds: [11, 12, 13, 14], frames: 120}
    - sim: {sensor: vlp16, seeds: [21, 22], frames: 120}
    - sim: {sensor: os1-64, seeds: [31, 32], frames: 120}
    - sim: {sensor: os1-128, seeds: [41, 42], frames: 120}
  val:
    - sim: {sensor: hdl64, seeds: [101], frames: 80}
    - sim: {sensor: hdl32, seeds: [102], frames: 80}
  min_offset: 1
  max_offset: 12
  global_prob: 0.5
  val_offset: 10
  val_pairs: 24
steps: 200000
lr: 0.0001
weight_decay: 0.0001
halve_every: 40000
checkpoint_minutes: 4
val_every: 500
log_every: 20
workers: 1
threads: 2
seed: 0
device: cpu
