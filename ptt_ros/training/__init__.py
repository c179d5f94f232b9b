"""Training the Point Tree Transformer: configs, pair sampling with augmentation, the resumable loop."""
