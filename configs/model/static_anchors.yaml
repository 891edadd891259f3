# DiffusionDrive-like baseline: static residual anchors only (no dynamic heads); unlike anchdrive.yaml its
# forecast head works about constant velocity (no forecast stage) and it has 2 own-mode epochs (docs/model.md).
name: static_anchors
features:
  raster: {size_px: 128, extent_m: 64.0, forward_shift_m: 16.0}
  tokens: {max_objects: 32, max_polylines: 64, points_per_polyline: 10}
norm: {margin: 1.2}
network: {d_model: 64, num_heads: 4, bev_channels: [32, 32, 64], decoder_layers: 2, ffn_mult: 2, dropout: 0.1}
anchors: {num_static: 16, dynamic_heads: [], kmeans_seed: 0}
diffusion: {train_timesteps: 1000, beta_start: 1.0e-4, beta_end: 0.02, train_max_t: 50, inference_t: 2,
            denoising_steps: 2}
loss: {score: ce, positive: static, score_weight: 1.0, traj_weight: 1.0, dynamic_wta_weight: 1.0,
       dynamic_all_weight: 0.1, forecast_weight: 0.5, subscore_weight: 1.0}
forecast: {enabled: true, modes: 6, layers: 1}
subscores: {enabled: true, own_mode_epochs: 2}
selection: {rule: learned, imitation_weight: 0.03}
train: {epochs: 3, batch_size: 64, lr: 1.0e-3, weight_decay: 1.0e-4, warmup_steps: 100, seed: 0, max_val_samples: 2000,
        mirror_prob: 0.5, patience: 3}
