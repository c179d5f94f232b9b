# The recipe of weights/ptt_attention.pt from scratch on 2 CPU cores: eight stages in order, each a training config
# of its own, warm-started from the stage before. `ptt train --config config/train.yaml` runs what is not yet done and
# resumes an interrupted stage from its checkpoint; the weights of each stage land in runs/recipe/<stage>.pt, the
# last one is the shipped file (its calibration: bench/confidence.py, docs/training.md). The sixth stage is
# weights/ptt_cpu.pt; the last two read labelled real recordings: label them first (config/train_attention.yaml).
out_dir: runs/recipe
stages:
  - {name: offsets, config: config/train_cpu_offsets.yaml, steps: 5474}
  - {name: match, config: config/train_cpu.yaml, steps: 10000, init: offsets}
  - {name: coarse, config: config/train_cpu_finetune.yaml, steps: 4500, init: match,
     average: [2000, 2500, 3000, 3500, 4000, 4500]}
  - {name: base, config: config/train_cpu_fine.yaml, steps: 10314, init: coarse,
     average: [5000, 6000, 7000, 8000, 9000, 10000]}
  - {name: local_far, config: config/train_local_far.yaml, steps: 3200, init: base, average: [800, 1200, 1600, 2000]}
  - {name: ptt_cpu, config: config/train_local_hold.yaml, steps: 2140, init: local_far, hold: local_far,
     average: [800, 1200, 1600]}
  - {name: attention, config: config/train_attention.yaml, steps: 7000, init: ptt_cpu}
  - {name: ptt_attention, config: config/train_attention_joint.yaml, steps: 4000, init: attention, hold: ptt_cpu}
