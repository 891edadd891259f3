anchors:
  dynamic_heads: []
  kmeans_seed: 0
  num_static: 16
diffusion:
  beta_end: 0.02
  beta_start: 0.0001
  denoising_steps: 2
  inference_t: 8
  train_max_t: 50
  train_timesteps: 1000
features:
  raster:
    extent_m: 64.0
    forward_shift_m: 16.0
    size_px: 128
    speed_scale_mps: 20.0
  tokens:
    max_collision_agents: 64
    max_objects: 32
    max_polylines: 64
    points_per_polyline: 20
    polyline_max_length_m: 30.0
loss:
  dynamic_all_weight: 0.1
  dynamic_wta_weight: 1.0
  heading_weight: 1.0
  score: ce
  score_weight: 1.0
  traj_weight: 1.0
name: static_anchors
network:
  bev_channels:
  - 16
  - 32
  - 64
  d_model: 64
  decoder_layers: 2
  dropout: 0.0
  ffn_mult: 2
  num_heads: 4
norm:
  x_range_m:
  - -2.0
  - 82.0
  y_range_m:
  - -32.0
  - 32.0
train:
  batch_size: 64
  epochs: 8
  feature_workers: 2
  grad_clip: 5.0
  lr: 0.001
  max_samples: null
  max_val_samples: null
  num_workers: 0
  seed: 0
  threads: null
  val_every_epochs: 1
  warmup_steps: 100
  weight_decay: 0.0001
