# Ego-status MLP baseline: ego history + command → 8 poses.
hidden: 128
layers: 3
epochs: 40
batch_size: 256
lr: 2.0e-3
weight_decay: 1.0e-4
seed: 0
workers: 1
