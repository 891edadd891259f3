anchors:
  dynamic_heads:
  - bev
  - objects
  - map
  kmeans_seed: 0
  num_static: 16
diffusion:
  beta_end: 0.02
  beta_start: 0.0001
  denoising_steps: 2
  inference_t: 2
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
    points_per_polyline: 10
    polyline_max_length_m: 30.0
forecast:
  base: constant_velocity
  enabled: true
  head_epochs: 0
  head_lr: 0.001
  layers: 1
  median_weight: 1.0
  modes: 6
loss:
  dynamic_all_weight: 0.1
  dynamic_wta_weight: 1.0
  forecast_weight: 0.5
  positive: static
  score: ce
  score_weight: 1.0
  subscore_weight: 1.0
  traj_weight: 1.0
name: heads_bev_objects_map
network:
  bev_channels:
  - 32
  - 32
  - 64
  d_model: 64
  decoder_layers: 2
  dropout: 0.1
  ffn_mult: 2
  num_heads: 4
norm:
  margin: 1.2
selection:
  dynamic_log_offset: 0.0
  imitation_weight: 0.03
  rule: learned
subscores:
  enabled: true
  own_mode_epochs: 2
  own_mode_lr: 0.0003
  train_candidates: 16
  vocabulary: 64
train:
  batch_size: 64
  early_stop_metric: min_fde_m
  epochs: 3
  feature_workers: 2
  grad_clip: 5.0
  lr: 0.001
  max_samples: null
  max_val_samples: 2000
  mirror_prob: 0.5
  num_workers: 0
  patience: 3
  seed: 0
  threads: null
  val_every_epochs: 1
  warmup_steps: 100
  weight_decay: 0.0001
