# Session 6 experiment, NOT shipped: the shipped weights (the far fine-tune's mean) fine-tuned for the
# Registrar's later passes. `ptt train --config config/train_cpu_refine.yaml [--resume]`. Measured (see
# weights/MODEL_CARD.md): the matching lean shrank, but the mean of steps 2,500-5,500 registered 80 % of the global
# velodyne32 draws instead of 100 %.
# bench/matching_bias.py: on a pair already aligned, the network's matches lean toward "no motion" by about 13 %
# of the sensor displacement, and those pre-aligned pairs are what passes 2-8 see; training never showed them
# (each source stays in its own sensor frame). prealign_prob puts a third of the pairs there. Pairs 1-20 frames
# apart: the far fine-tune (4-20) doubled the network-alone odometry drift.
name: ptt_cpu
out_dir: runs/ptt_cpu_refine
model_profile: cpu
model:
  # Session 2: the decoder matches superpoints (softmax-weighted mean of the other cloud's superpoints). The
  # paper's coordinate regression ('coords', then 'offsets' from step 3200) stayed near identity-level translation
  # error for 5,474 steps on 2 cores; that run's backbone and encoder start this one.
  decoder: matching
  # Session 3, from step ~16,500: InfoNCE on the decoder's own matching logits (bench/matching_bias.py showed its
  # matches leaning about 10 % of the sensor displacement toward "the same place relative to my sensor")
  lambda_match: 0.5
init_weights: weights/ptt_cpu.pt   # the shipped file (session 5)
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
  # Session 5: 4-20 frames apart (about 2-26 m) instead of 1-12
  min_offset: 1
  max_offset: 20
  # Offsets run, from step 2000: mostly odometry-like pairs in the vehicle frame (x forward); full yaw invariance
  # did not progress in 2000 steps on 2 cores. Matching run, from step 2000: the "global" pairs turn at most 20 deg
  # (with up to 10 m and 5 deg tilt), because Registrar's heading search (30 deg steps) covers any heading.
  # Session 3, from step ~14,500: 0.4 instead of 0.15. Moving an aligned test pair by dx along the road, the
  # step-10,000 model answered about -0.8 dx (shrinkage toward "no motion"): more pairs with a random offset
  # should stop it trusting equal absolute positions.
  # Session 4, from step 22,280: 1.0. The encoder adds a sinusoidal encoding of each cloud's own coordinates
  # (the paper's PE), so with sensor-frame pairs "same absolute place" is a usable cue; offsetting every pair
  # leaves geometry as the only one. Measured to step 28,323: simulated validation RR up (83 %), velodyne32 RR down
  # (55 % at step 27,500 against the shipped step 10,000's 100 %); see weights/MODEL_CARD.md before resuming.
  # Session 5 (this fine-tune): 0.15, the matching run's value up to step 10,000
  global_prob: 0.15
  # Session 6: the later passes' situation (source in the target frame up to 1 m / 3 deg)
  prealign_prob: 0.35
  prealign_m: 1.0
  prealign_deg: 3.0
  yaw_deg: 20.0
  pair_yaw_deg: 0.0
  val_offset: 10
  val_pairs: 24
steps: 200000
lr: 0.0001   # the paper's value; 3e-4 from step 800 of the offsets run to step ~7,200 of the matching run, then 1e-4
weight_decay: 0.0001
halve_every: 40000
checkpoint_minutes: 4
val_every: 500
keep_exports: true
log_every: 20
workers: 1
threads: 1   # main process; the data worker takes the other core (2 threads with a busy worker spin-wait)
seed: 0
device: cpu
