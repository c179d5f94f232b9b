# Stage 2 of config/train.yaml: the matching decoder (the softmax mean of the other cloud's superpoints), from
# stage 1's offsets network, simulated drives of several sensors.
name: ptt_cpu
out_dir: runs/recipe/match
model_profile: cpu
model:
  # the decoder matches superpoints (a softmax-weighted mean of the other cloud's): on 2 cores the paper's
  # coordinate regression stayed near an identity guess's translation error (weights/MODEL_CARD.md)
  decoder: matching
  # InfoNCE on the decoder's own matching logits, against matches that lean toward the sensor's own position
  lambda_match: 0.5
init_weights: runs/recipe/offsets.pt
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
  # share of pairs whose source moves by a random motion (up to 10 m, 5 deg tilt, yaw_deg): the "global" pairs
  # turn at most 20 deg, because the Registrar's heading search covers any heading
  global_prob: 1.0
  yaw_deg: 20.0
  pair_yaw_deg: 0.0
  val_offset: 10
  val_pairs: 24
steps: 10000
lr: 0.0001   # the paper's value
weight_decay: 0.0001
halve_every: 40000
checkpoint_minutes: 4
val_every: 500
log_every: 20
workers: 1
threads: 1   # main process; the data worker takes the other core (2 threads with a busy worker spin-wait)
seed: 0
device: cpu
