"""Schema of `configs/model/*.yaml`: features, network size, anchors, diffusion, losses, training.

Every section is a `StrictModel`, so an unknown key or a bad value names the key path.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from hybridplan.config import StrictModel

DYNAMIC_HEADS = ("bev", "objects", "map", "command")
"""Names of the four dynamic anchor heads, in their fixed order."""


class RasterConfig(StrictModel):
    """BEV raster: `size_px` × `size_px` cells over `extent_m` × `extent_m`, shifted forward.

    The raster covers x ∈ [-extent/2 + forward_shift, extent/2 + forward_shift] (ego frame,
    x forward) and y ∈ [-extent/2, extent/2]; the default 16 m shift puts 48 m ahead and 16 m
    behind the ego, since the 4 s plan lies almost entirely ahead.
    """

    size_px: int = Field(128, ge=16, le=512)
    extent_m: float = Field(64.0, gt=0)
    forward_shift_m: float = Field(16.0, ge=0)
    speed_scale_mps: float = Field(20.0, gt=0)
    """Agent speed channel: speed / speed_scale, clipped to [0, 1]."""


class TokenConfig(StrictModel):
    max_objects: int = Field(32, ge=1, le=256)
    max_polylines: int = Field(64, ge=1, le=512)
    points_per_polyline: int = Field(10, ge=2, le=100)
    polyline_max_length_m: float = Field(30.0, gt=0)
    """Polylines longer than this are cut into pieces before resampling, so their points stay dense."""
    max_collision_agents: int = Field(64, ge=1, le=512)
    """Agents kept per sample for the validation collision check (not a model input)."""


class FeatureConfig(StrictModel):
    raster: RasterConfig = Field(default_factory=RasterConfig)
    tokens: TokenConfig = Field(default_factory=TokenConfig)


class NormConfig(StrictModel):
    """The diffusion's normalisation of residual coefficients (`model/anchors.py`): per dimension the
    largest |a| over the static anchors times `margin`; computed at training, stored in the checkpoint."""

    margin: float = Field(1.2, ge=1.0, le=3.0)


class NetworkConfig(StrictModel):
    d_model: int = Field(64, ge=8, le=512)
    num_heads: int = Field(4, ge=1, le=16)
    bev_channels: tuple[int, int, int] = (32, 32, 64)
    """CNN widths of the stride-4 stem, the next layer and the stride-8 layers; the BEV feature map is
    (d_model, size/8, size/8)."""
    decoder_layers: int = Field(2, ge=1, le=6)
    ffn_mult: int = Field(2, ge=1, le=8)
    dropout: float = Field(0.1, ge=0, lt=1)
    """Dropout on attention weights and feed-forward outputs (training only)."""

    @model_validator(mode="after")
    def _heads_divide(self):
        if self.d_model % self.num_heads:
            raise ValueError(f"d_model {self.d_model} must be divisible by num_heads {self.num_heads}")
        return self


class AnchorConfig(StrictModel):
    num_static: int = Field(16, ge=1, le=256)
    """k-means clusters of the training split's human futures."""
    dynamic_heads: list[Literal["bev", "objects", "map", "command"]] = Field(
        default_factory=lambda: list(DYNAMIC_HEADS))
    """Dynamic heads switched on; [] gives the static-anchors-only (DiffusionDrive-like) baseline."""
    kmeans_seed: int = 0

    @model_validator(mode="after")
    def _unique(self):
        if len(set(self.dynamic_heads)) != len(self.dynamic_heads):
            raise ValueError(f"dynamic_heads: duplicates in {self.dynamic_heads}")
        self.__dict__["dynamic_heads"] = [h for h in DYNAMIC_HEADS if h in self.dynamic_heads]
        return self


class DiffusionConfig(StrictModel):
    train_timesteps: int = Field(1000, ge=10)
    beta_start: float = Field(1e-4, gt=0)
    beta_end: float = Field(0.02, gt=0)
    train_max_t: int = Field(50, ge=1)
    """Training noises the anchors at t uniform in [0, train_max_t)."""
    inference_t: int = Field(8, ge=0)
    """Inference noises the anchors at this t, then runs `denoising_steps` DDIM steps to the clean end
    (at most t steps). The schema's 8 admits every step count; the shipped configs choose 2 on val."""
    denoising_steps: int = Field(2, ge=1, le=5)

    @model_validator(mode="after")
    def _within(self):
        if self.train_max_t > self.train_timesteps or self.inference_t >= self.train_timesteps:
            raise ValueError("train_max_t and inference_t must lie within train_timesteps")
        if self.denoising_steps > max(1, self.inference_t + 1):
            raise ValueError(f"denoising_steps {self.denoising_steps} do not fit below inference_t {self.inference_t}")
        return self


class LossConfig(StrictModel):
    score: Literal["ce", "focal"] = "ce"
    """Mode score loss: softmax cross-entropy over the modes or sigmoid focal (γ 2, α 0.25)."""
    positive: Literal["anchor", "static", "prediction"] = "static"
    """The positive mode: the hybrid anchor closest to the human future, the closest static anchor
    (DiffusionDrive), or the mode whose refined output is closest."""
    score_weight: float = Field(1.0, ge=0)
    traj_weight: float = Field(1.0, ge=0)
    dynamic_wta_weight: float = Field(1.0, ge=0)
    dynamic_all_weight: float = Field(0.1, ge=0)
    """Small L1 term on every dynamic head, so no head is left untrained by winner-takes-all."""
    forecast_weight: float = Field(0.5, ge=0)
    """Agent forecasts: winner-takes-all L1 over modes plus cross-entropy on the winning mode."""
    subscore_weight: float = Field(1.0, ge=0)
    """Learned sub-scores: binary cross-entropy against the cached eval-mode scorer targets."""


class ForecastConfig(StrictModel):
    """Agent forecasts on the sparse branch: object tokens attend to each other, the map and the BEV."""

    enabled: bool = True
    modes: int = Field(6, ge=1, le=16)
    layers: int = Field(1, ge=1, le=4)
    median_weight: float = Field(1.0, ge=0)
    """Weight of a plain L1 on mode 0, which makes it the single best forecast (the conditional median)."""
    base: Literal["constant_velocity", "lane_following"] = "constant_velocity"
    """What each mode's residual is added to: constant velocity along the agent's heading, or the
    scorer's lane-following rule forecast of that agent (`FeatureExtractor.rule_forecasts`), so the
    head learns only where agents leave the rule (queues that stop, turns, lane changes)."""
    head_epochs: int = Field(0, ge=0)
    """Forecast-head stage after the main epochs: the head alone, re-initialised, on frozen tokens
    (the epoch with the lowest val forecast loss is kept); 0 skips it."""
    head_lr: float = Field(1e-3, gt=0)


class SubScoreConfig(StrictModel):
    """Learned EPDMS sub-scores (NC, DAC, DDC, TLC, EP, TTC, LK, HC) of any candidate trajectory."""

    enabled: bool = True
    vocabulary: int = Field(64, ge=1, le=1024)
    """Residual k-means trajectories scored per training sample (beside the PDM proposals and the human)."""
    train_candidates: int = Field(16, ge=1, le=1024)
    """Candidates per sample (drawn at random from the scored set at every step) the head trains on."""
    own_mode_epochs: int = Field(0, ge=0)
    """After training, epochs of head-only training on the model's own modes (scored in eval mode once,
    `targets.build_own_mode_targets`) beside `train_candidates` of the set above; 0 = no such stage."""
    own_mode_lr: float = Field(3e-4, gt=0)


class SelectionConfig(StrictModel):
    """How the model's own top mode is chosen: `imitation` (the mode score alone) or `learned`
    (log mode score × `imitation_weight` + log of the EPDMS formula over the learned sub-scores)."""

    rule: Literal["imitation", "learned"] = "learned"
    imitation_weight: float = Field(0.03, ge=0)
    dynamic_log_offset: float = Field(0.0, le=0)
    """Added to the dynamic modes' log selection score (the imitation rule scales their score by its
    exp): a negative offset makes a dynamic mode win only by that margin. It was −1 for a head
    trained without the model's own modes (over-confident on the dynamic ones); with the own-mode
    stage (`SubScoreConfig.own_mode_epochs`) 0 is as good on val (`docs/RESULTS.md`)."""


class TrainConfig(StrictModel):
    epochs: int = Field(10, ge=1)
    batch_size: int = Field(64, ge=1)
    lr: float = Field(1e-3, gt=0)
    weight_decay: float = Field(1e-4, ge=0)
    warmup_steps: int = Field(100, ge=0)
    grad_clip: float = Field(5.0, gt=0)
    seed: int = 0
    max_samples: int | None = Field(None, ge=1)
    """Cap on training samples (a seeded random subset); None = the whole split."""
    max_val_samples: int | None = Field(None, ge=1)
    val_every_epochs: int = Field(1, ge=1)
    num_workers: int = Field(0, ge=0)
    feature_workers: int = Field(2, ge=1)
    threads: int | None = Field(None, ge=1)
    mirror_prob: float = Field(0.5, ge=0, le=1)
    """Probability that a training sample is mirrored left-right (y → -y, LEFT ↔ RIGHT command)."""
    patience: int | None = Field(3, ge=1)
    """Early stopping: stop after this many validations without a better `early_stop_metric`; the
    exported checkpoint is the best one (None: train every epoch, keep the best)."""
    early_stop_metric: Literal["min_fde_m", "ade_m", "subscore_bce"] = "min_fde_m"
    """The val metric (lower is better) that picks the best epoch: min-over-modes FDE by default, as the
    top mode's ADE moves with the selection rule, not only with what the model learns."""


class ModelConfig(StrictModel):
    name: str = "anchdrive"
    features: FeatureConfig = Field(default_factory=FeatureConfig)
    norm: NormConfig = Field(default_factory=NormConfig)
    network: NetworkConfig = Field(default_factory=NetworkConfig)
    anchors: AnchorConfig = Field(default_factory=AnchorConfig)
    diffusion: DiffusionConfig = Field(default_factory=DiffusionConfig)
    loss: LossConfig = Field(default_factory=LossConfig)
    forecast: ForecastConfig = Field(default_factory=ForecastConfig)
    subscores: SubScoreConfig = Field(default_factory=SubScoreConfig)
    selection: SelectionConfig = Field(default_factory=SelectionConfig)
    train: TrainConfig = Field(default_factory=TrainConfig)
