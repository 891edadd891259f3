# AnchDrive: 16 static residual anchors + 4 dynamic heads (20 anchors), truncated DDIM on smooth
# residual coefficients, 2 steps; agent forecasts and learned sub-scores on the sparse branch.
name: anchdrive
features:
  raster: {size_px: 128, extent_m: 64.0, forward_shift_m: 16.0}
  tokens: {max_objects: 32, max_polylines: 64, points_per_polyline: 10}
norm: {margin: 1.2}
network: {d_model: 64, num_heads: 4, bev_channels: [32, 32, 64], decoder_layers: 2, ffn_mult: 2, dropout: 0.1}
anchors: {num_static: 16, dynamic_heads: [bev, objects, map, command], kmeans_seed: 0}
diffusion: {train_timesteps: 1000, beta_start: 1.0e-4, beta_end: 0.02, train_max_t: 50, inference_t: 2,
            denoising_steps: 2}
loss: {score: ce, positive: static, score_weight: 1.0, traj_weight: 1.0, dynamic_wta_weight: 1.0,
       dynamic_all_weight: 0.1, forecast_weight: 0.5, subscore_weight: 1.0}
forecast: {enabled: true, modes: 6, layers: 1, base: lane_following, head_epochs: 10}
subscores: {enabled: true, own_mode_epochs: 4}   # 4 rather than 2: val +0.23 ± 0.15 EPDMS as the planner (docs/RESULTS.md)
selection: {rule: learned, imitation_weight: 0.03, dynamic_log_offset: 0.0}
train: {epochs: 3, batch_size: 64, lr: 1.0e-3, weight_decay: 1.0e-4, warmup_steps: 100, seed: 0, max_val_samples: 2000,
        mirror_prob: 0.5, patience: 3}
