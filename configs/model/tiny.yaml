# A tiny model for tests: 32 px raster, d_model 16, 4 static anchors, 1 decoder layer.
name: tiny
features:
  raster: {size_px: 32, extent_m: 64.0, forward_shift_m: 16.0}
  tokens: {max_objects: 8, max_polylines: 16, points_per_polyline: 8, max_collision_agents: 16}
network: {d_model: 16, num_heads: 2, bev_channels: [8, 8, 16], decoder_layers: 1, ffn_mult: 2}
anchors: {num_static: 4, dynamic_heads: [bev, objects, map, command], kmeans_seed: 0}
diffusion: {denoising_steps: 2}
subscores: {vocabulary: 8}
train: {epochs: 1, batch_size: 8, lr: 3.0e-3, warmup_steps: 0, seed: 0, feature_workers: 1, threads: 1}
