"""The AnchDrive network: encoders, agent interaction, dynamic anchor heads, hybrid anchors, the
truncated-diffusion decoder, and the forecast and sub-score heads.

Trajectories live in the smooth residual basis of `basis` (constant velocity from the t0 speed
plus a quintic residual, 4 × 2 coefficients): anchors, diffusion samples and refined outputs are
coefficient vectors, so every output is smooth and starts at the ego's state by construction;
headings come from the analytic velocity. The diffusion runs on the coefficients normalised by
`CoefficientNorm` (per-dimension half-ranges chosen from the training data so every anchor lies
inside). The decoder predicts the clean coefficients as ``x_t / sqrt(ᾱ_t) + Δ`` with Δ from a
zero-initialised layer, so an untrained refinement returns its (un-noised) input unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from hybridplan.model.anchors import CoefficientNorm
from hybridplan.model.basis import COEFFS, TrajectoryBasis
from hybridplan.model.config import ModelConfig
from hybridplan.model.diffusion import DDIMScheduler
from hybridplan.model.encoders import (CommandEncoder, EgoEncoder, MapEncoder, ObjectEncoder, RasterBEVEncoder,
                                       mlp)
from hybridplan.model.features import RULE_KEY
from hybridplan.model.heads import (POINT_SCALE_M, AgentInteraction, AgentState, Forecast, ForecastHead, SubScoreHead,
                                    forecast_loss, predicted_epdms, subscore_loss)
from hybridplan.model.layers import CrossAttention, FeedForward, sine_embed, timestep_embed

POSES = 8
EGO_SPEED_INDEX = 15
PROBE_CHANNELS = ("drivable", "centerline", "lane_boundary", "road_edge", "stop_line_light")
"""Raster channels read at full resolution under trajectory points and the ego box's corners (map probes)."""
"""Index of the t0 speed (/ 10 m/s) in the ego status vector (`features.ego_vector`)."""


@dataclass
class Context:
    """Encoded scene. Key padding masks are True where a token is padding (a learned null token
    is always present, so no query attends to nothing)."""

    bev_map: torch.Tensor       # (B, d, H', W')
    bev_tokens: torch.Tensor    # (B, H'W', d) with positions
    objects: torch.Tensor       # (B, 1 + No, d) after agent interaction
    objects_pad: torch.Tensor   # (B, 1 + No)
    map: torch.Tensor           # (B, 1 + Nm, d)
    map_pad: torch.Tensor       # (B, 1 + Nm)
    command: torch.Tensor       # (B, 2, d): command embedding and a null token
    ego_tokens: torch.Tensor    # (B, 2, d): ego status and command
    ego: torch.Tensor           # (B, d)
    speed_mps: torch.Tensor     # (B,) ego speed at t0
    object_features: torch.Tensor  # (B, No, OBJECT_DIM) the raw object features
    objects_mask: torch.Tensor  # (B, No) True where a slot holds an object
    scene_tokens: torch.Tensor  # (B, 1 + No + 1 + Nm + 2, d): objects, map and ego tokens, each with a type embedding
    scene_pad: torch.Tensor     # (B, 1 + No + 1 + Nm + 2)
    probe_map: torch.Tensor     # (B, 5, H, W) raster map channels in [0, 1] (`PROBE_CHANNELS`), full resolution
    ego_size_m: torch.Tensor    # (B, 2) ego length, width
    forecast: Forecast | None


@dataclass
class LayerOutput:
    coeffs_n: torch.Tensor  # (B, M, 4, 2) normalised clean-sample prediction
    logit: torch.Tensor     # (B, M) mode score logits


@dataclass
class SampleOutput:
    """What `AnchDriveNet.sample` returns (ego frame at t0)."""

    poses: torch.Tensor          # (B, M, 8, 3) refined candidates
    scores: torch.Tensor         # (B, M) imitation mode scores in [0, 1]
    anchors: torch.Tensor        # (B, M, 8, 3) the hybrid anchors the candidates started from
    subscores: torch.Tensor | None  # (B, M, 8) learned sub-score probabilities
    selection: torch.Tensor      # (B, M) the score the top mode is chosen by
    forecast: Forecast | None
    context: Context
    extra_subscores: torch.Tensor | None = None  # (B, E, 8) of the `extra_xy` candidates given to `sample`


class DynamicAnchorGenerator(nn.Module):
    """One query per head (from the ego status) attends to its stream; the queries are fused by
    self-attention; a separate MLP per head gives one anchor's normalised residual coefficients,
    zero-initialised (an untrained head proposes constant velocity)."""

    def __init__(self, heads: list[str], d: int, num_heads: int, ffn_mult: int, dropout: float):
        super().__init__()
        self.heads = list(heads)
        self.query = nn.Parameter(torch.randn(len(heads), d) * 0.02)
        self.attn = nn.ModuleDict({h: CrossAttention(d, num_heads, dropout) for h in heads})
        self.fuse = CrossAttention(d, num_heads, dropout)
        self.ffn = FeedForward(d, ffn_mult, dropout)
        self.out = nn.ModuleDict({h: mlp([d, d, COEFFS * 2], zero_last=True) for h in heads})

    def forward(self, ctx: Context) -> torch.Tensor:
        """→ (B, H, 4, 2) normalised coefficients per head."""
        streams = {"bev": (ctx.bev_tokens, None), "objects": (ctx.objects, ctx.objects_pad),
                   "map": (ctx.map, ctx.map_pad), "command": (ctx.command, None)}
        qs = []
        for i, h in enumerate(self.heads):
            keys, pad = streams[h]
            qs.append(self.attn[h](ctx.ego[:, None] + self.query[i], keys, key_padding_mask=pad))
        q = torch.cat(qs, dim=1)
        q = self.ffn(self.fuse(q, q))
        out = torch.stack([self.out[h](q[:, i]) for i, h in enumerate(self.heads)], dim=1)
        return out.view(q.shape[0], len(self.heads), COEFFS, 2)


class DecoderLayer(nn.Module):
    """BEV and map probes at the trajectory points, self-attention over modes, one cross-attention to the
    scene tokens (objects, map, ego and command, told apart by a type embedding), FFN, FiLM by the timestep;
    heads give coefficient offsets (zero-initialised) and a score."""

    def __init__(self, d: int, num_heads: int, ffn_mult: int, dropout: float):
        super().__init__()
        self.bev_proj = nn.Linear(POSES * d, d)
        self.probe_proj = nn.Linear(POSES * (len(PROBE_CHANNELS) + 1), d)
        self.bev_norm = nn.LayerNorm(d)
        self.self_attn = CrossAttention(d, num_heads, dropout)
        self.scene_attn = CrossAttention(d, num_heads, dropout)
        self.ffn = FeedForward(d, ffn_mult, dropout)
        self.film = nn.Linear(d, 2 * d)
        self.offset = mlp([d, d, COEFFS * 2], zero_last=True)
        self.score = mlp([d, d, 1])

    def forward(self, q, bev_samples, probes, ctx: Context, t_emb):
        b, m, _ = q.shape
        q = self.bev_norm(q + self.bev_proj(bev_samples) + self.probe_proj(probes))
        q = self.self_attn(q, q)
        q = self.scene_attn(q, ctx.scene_tokens, key_padding_mask=ctx.scene_pad)
        q = self.ffn(q)
        scale, shift = self.film(t_emb).chunk(2, dim=-1)
        q = q * (1 + scale[:, None]) + shift[:, None]
        return q, self.offset(q).view(b, m, COEFFS, 2), self.score(q).squeeze(-1)


class AnchDriveNet(nn.Module):
    def __init__(self, config: ModelConfig, static_anchors: torch.Tensor, coeff_scale: torch.Tensor):
        super().__init__()
        self.config = config
        net, feat = config.network, config.features
        d = net.d_model
        k = config.anchors.num_static
        if tuple(static_anchors.shape) != (k, COEFFS, 2):
            raise ValueError(f"static anchors: expected shape ({k}, {COEFFS}, 2), got {tuple(static_anchors.shape)}")
        if tuple(coeff_scale.shape) != (COEFFS, 2):
            raise ValueError(f"coefficient scale: expected shape ({COEFFS}, 2), got {tuple(coeff_scale.shape)}")
        self.register_buffer("static_anchors", static_anchors.float().clone())
        self.basis = TrajectoryBasis()
        self.norm = CoefficientNorm(coeff_scale)
        dc = config.diffusion
        self.scheduler = DDIMScheduler(dc.train_timesteps, dc.beta_start, dc.beta_end)
        r = feat.raster
        self.bev_x_min_m = -r.extent_m / 2 + r.forward_shift_m
        self.bev_y_max_m = r.extent_m / 2
        self.bev_extent_m = r.extent_m
        self.bev = RasterBEVEncoder(net, feat)
        cells = (r.size_px + 7) // 8
        self.bev_pos = nn.Parameter(torch.randn(1, cells * cells, d) * 0.02)
        self.objects = ObjectEncoder(d)
        self.map = MapEncoder(d)
        self.ego = EgoEncoder(d)
        self.command = CommandEncoder(d)
        self.null_tokens = nn.Parameter(torch.randn(3, d) * 0.02)
        self.token_type = nn.Parameter(torch.randn(3, d) * 0.02)
        """Added to the object, map and ego tokens where they are keys of one attention."""
        fc = config.forecast
        self.interaction = AgentInteraction(d, net.num_heads, net.ffn_mult, net.dropout, fc.layers)
        self.forecaster = ForecastHead(d, fc.modes, fc.base) if fc.enabled else None
        self.heads = list(config.anchors.dynamic_heads)
        self.dynamic = (DynamicAnchorGenerator(self.heads, d, net.num_heads, net.ffn_mult, net.dropout)
                        if self.heads else None)
        self.query = mlp([POSES * 2 * 2 * 8, d, d])
        self.coeff_in = nn.Linear(COEFFS * 2, d)
        self.source = nn.Embedding(1 + len(self.heads), d)
        self.time = mlp([d, d, d])
        self.layers = nn.ModuleList([DecoderLayer(d, net.num_heads, net.ffn_mult, net.dropout)
                                     for _ in range(net.decoder_layers)])
        self.subscore_head = SubScoreHead(d, net.num_heads, net.ffn_mult, net.dropout) \
            if config.subscores.enabled else None
        self.register_buffer("source_ids", torch.tensor([0] * k + list(range(1, 1 + len(self.heads)))),
                             persistent=False)
        from hybridplan.model.features import RASTER_CHANNELS

        self.register_buffer("probe_index", torch.tensor([RASTER_CHANNELS.index(c) for c in PROBE_CHANNELS]),
                             persistent=False)

    @property
    def anchor_sources(self) -> tuple[str, ...]:
        return ("static",) * self.config.anchors.num_static + tuple(self.heads)

    # ------------------------------------------------------------------ encoding
    def encode(self, batch: dict[str, torch.Tensor]) -> Context:
        bev_map = self.bev(batch)
        b, d = bev_map.shape[:2]
        bev_tokens = bev_map.flatten(2).transpose(1, 2) + self.bev_pos[:, : bev_map.shape[2] * bev_map.shape[3]]
        null = self.null_tokens[None].expand(b, -1, -1)
        valid = torch.ones(b, 1, dtype=torch.bool, device=bev_map.device)
        objects = torch.cat([null[:, :1], self.objects(batch["objects"])], dim=1)
        objects_pad = ~torch.cat([valid, batch["objects_mask"]], dim=1)
        map_tokens = torch.cat([null[:, 1:2], self.map(batch["map_points"], batch["map_type"], batch["map_light"])],
                               dim=1)
        map_pad = ~torch.cat([valid, batch["map_mask"]], dim=1)
        objects = self.interaction(objects, objects_pad, map_tokens, map_pad, bev_tokens)
        forecast = None
        if self.forecaster is not None:
            forecast = self.forecaster(objects[:, 1:], batch["objects"], self.basis, self.norm.scale,
                                       batch.get(RULE_KEY))
        ego = self.ego(batch["ego"])
        cmd = self.command(batch["command"])
        speed = (batch["ego"][:, EGO_SPEED_INDEX] * 10.0).clamp(min=0.0)
        probe = batch["raster"][:, self.probe_index].to(torch.float32, copy=True).mul_(1.0 / 255.0)
        size = torch.stack([batch["ego"][:, 20] * 5.0, batch["ego"][:, 21] * 2.0], dim=-1)
        ego_tokens = torch.stack([ego, cmd], dim=1)
        scene = torch.cat([objects + self.token_type[0], map_tokens + self.token_type[1],
                           ego_tokens + self.token_type[2]], dim=1)
        scene_pad = torch.cat([objects_pad, map_pad, torch.zeros_like(objects_pad[:, :2])], dim=1)
        return Context(bev_map, bev_tokens, objects, objects_pad, map_tokens, map_pad,
                       torch.stack([cmd, null[:, 2]], dim=1), ego_tokens, ego, speed,
                       batch["objects"], batch["objects_mask"], scene, scene_pad, probe, size, forecast)

    # ------------------------------------------------------------------ trajectories
    def points(self, coeffs_n: torch.Tensor, ctx: Context) -> torch.Tensor:
        """Poses (B, M, 8, 2) of normalised coefficients (B, M, 4, 2)."""
        return self.basis.points(self.norm.denormalise(coeffs_n), ctx.speed_mps[:, None])

    def poses(self, coeffs_n: torch.Tensor, ctx: Context) -> torch.Tensor:
        """(x, y, heading) poses (B, M, 8, 3), heading from the analytic velocity."""
        return self.basis.poses(self.norm.denormalise(coeffs_n), ctx.speed_mps[:, None])

    def inference_noise_m(self, t: int) -> float:
        """Expected RMS distance (m) per pose between an anchor and the decoder's noisy start at timestep
        `t` (the scaled sample x_t / sqrt(ᾱ_t)): sqrt((1 − ᾱ_t) / ᾱ_t) · sqrt(Σ scale² / 8), since the basis
        is orthonormal at the 8 pose times."""
        a = float(self.scheduler.alpha_bar(int(t), self.norm.scale))
        return ((1 - a) / a) ** 0.5 * float((self.norm.scale ** 2).sum() / 8) ** 0.5

    def hybrid_anchors(self, ctx: Context) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Normalised coefficients of the static anchors followed by the dynamic ones (B, M, 4, 2),
        and the dynamic part alone."""
        b = ctx.ego.shape[0]
        static = self.norm.normalise(self.static_anchors)[None].expand(b, -1, -1, -1)
        if self.dynamic is None:
            return static, None
        dyn = self.dynamic(ctx)
        return torch.cat([static, dyn], dim=1), dyn

    def probe(self, ctx: Context, xy_m: torch.Tensor) -> torch.Tensor:
        """Map channels at full raster resolution under points (B, M, P, 2) → (B, M, P, 6): the five
        `PROBE_CHANNELS` in [0, 1] and a flag for points inside the raster (outside, the map is unknown)."""
        b, m, p = xy_m.shape[:3]
        gx = 2 * (xy_m[..., 0] - self.bev_x_min_m) / self.bev_extent_m - 1
        gy = 2 * (self.bev_y_max_m - xy_m[..., 1]) / self.bev_extent_m - 1
        grid = torch.stack([gx, gy], dim=-1).view(b, m * p, 1, 2)
        vals = F.grid_sample(ctx.probe_map, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        inside = ((gx.abs() <= 1) & (gy.abs() <= 1)).float()[..., None]
        return torch.cat([vals[..., 0].transpose(1, 2).reshape(b, m, p, -1), inside], dim=-1)

    def _bev_samples(self, ctx: Context, xy_m: torch.Tensor) -> torch.Tensor:
        """BEV features bilinearly sampled at points (B, M, 8, 2) → (B, M, 8·d)."""
        gx = 2 * (xy_m[..., 0] - self.bev_x_min_m) / self.bev_extent_m - 1
        gy = 2 * (self.bev_y_max_m - xy_m[..., 1]) / self.bev_extent_m - 1
        grid = torch.stack([gx, gy], dim=-1)
        s = F.grid_sample(ctx.bev_map, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        return s.permute(0, 2, 3, 1).reshape(*xy_m.shape[:2], -1)

    def decode(self, ctx: Context, x_n: torch.Tensor, t: torch.Tensor) -> list[LayerOutput]:
        """Predict the clean normalised coefficients from noisy ones (B, M, 4, 2) at timesteps t (B,)."""
        b, m = x_n.shape[:2]
        cur = x_n / self.scheduler.alpha_bar(t, x_n).sqrt()
        scale = x_n.new_tensor(POINT_SCALE_M)
        xy = self.points(cur, ctx)
        q = self.query(sine_embed(xy / scale).flatten(-2)) + self.coeff_in(cur.flatten(-2))
        q = q + self.source(self.source_ids[:m])[None]
        t_emb = self.time(timestep_embed(t, q.shape[-1]))
        outs = []
        for layer in self.layers:
            q, delta, logit = layer(q, self._bev_samples(ctx, xy), self.probe(ctx, xy).flatten(-2), ctx, t_emb)
            new = cur + delta
            outs.append(LayerOutput(new, logit))
            cur = new.detach()
            xy = self.points(cur, ctx)
        return outs

    def subscore_logits(self, ctx: Context, cand_xy: torch.Tensor) -> torch.Tensor:
        """Learned sub-score logits (B, C, 8) of candidate points (B, C, 8, 2)."""
        if ctx.forecast is not None:
            fxy, probs = ctx.forecast.xy_m.detach(), ctx.forecast.probs.detach()
        else:
            fxy, probs = self._constant_velocity_agents(ctx)
        corners = box_probe_points(cand_xy, ctx.ego_size_m)                              # (B, C, 8, 5, 2)
        probes = self.probe(ctx, corners.flatten(2, 3)).flatten(-2)
        return self.subscore_head(cand_xy, self._bev_samples(ctx, cand_xy), probes, fxy, probs, ctx.object_features,
                                  ctx.objects_mask, ctx.map, ctx.map_pad, ctx.ego_tokens)

    def _constant_velocity_agents(self, ctx: Context):
        """Constant-velocity futures (B, N, 1, 8, 2) of the objects, one mode of probability 1."""
        agents = AgentState.from_objects(ctx.object_features)
        zero = ctx.object_features.new_zeros(*agents.speed_mps.shape, 1, COEFFS, 2)
        xy = agents.to_ego(self.basis.points(zero, agents.speed_mps[..., None]))
        return xy, torch.ones_like(xy[..., 0, 0])

    # ------------------------------------------------------------------ training
    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Training loss on a batch with targets: (total, named parts)."""
        lc = self.config.loss
        ctx = self.encode(batch)
        gt = batch["future_xyh"][..., :2].float()
        parts: dict[str, torch.Tensor] = {}
        total = gt.new_zeros(())
        anchors, dyn = self.hybrid_anchors(ctx)
        if dyn is not None:
            err = pose_l1(self.points(dyn, ctx), gt[:, None])
            parts["dyn_wta"] = err.min(dim=1).values.mean()
            parts["dyn_all"] = err.mean()
            total = total + lc.dynamic_wta_weight * parts["dyn_wta"] + lc.dynamic_all_weight * parts["dyn_all"]
            anchors = anchors.detach()
        b = gt.shape[0]
        t = torch.randint(0, self.config.diffusion.train_max_t, (b,), device=gt.device)
        xt = self.scheduler.add_noise(anchors, torch.randn_like(anchors), t)
        outs = self.decode(ctx, xt, t)
        pos = self.positive(ctx, anchors, outs[-1], gt)
        rows = torch.arange(b, device=gt.device)
        score_loss = gt.new_zeros(())
        traj_loss = gt.new_zeros(())
        for out in outs:
            pred = self.points(out.coeffs_n[rows, pos][:, None], ctx)[:, 0]
            traj_loss = traj_loss + pose_l1(pred, gt).mean()
            score_loss = score_loss + score_loss_fn(out.logit, pos, lc.score)
        parts["traj"] = traj_loss
        parts["score"] = score_loss
        total = total + lc.traj_weight * traj_loss + lc.score_weight * score_loss
        if ctx.forecast is not None and "agent_boxes" in batch:
            parts["forecast"] = forecast_loss(ctx.forecast, batch["agent_boxes"], batch["objects_mask"],
                                              self.config.forecast.median_weight)
            total = total + lc.forecast_weight * parts["forecast"]
        if self.subscore_head is not None and "cand_xy" in batch:
            xy, scores, mask = draw_candidates(batch, self.config.subscores.train_candidates)
            logits = self.subscore_logits(ctx, xy)
            parts["subscore"] = subscore_loss(logits, scores, mask.float())
            total = total + lc.subscore_weight * parts["subscore"]
        return total, {k: v.detach() for k, v in parts.items()}

    def positive(self, ctx: Context, anchors_n: torch.Tensor, last: LayerOutput, gt: torch.Tensor) -> torch.Tensor:
        """Index of the positive mode per sample (see `LossConfig.positive`)."""
        rule = self.config.loss.positive
        source = last.coeffs_n.detach() if rule == "prediction" else anchors_n
        if rule == "static":
            source = source[:, : self.config.anchors.num_static]
        dist = (self.points(source, ctx) - gt[:, None]).norm(dim=-1).mean(dim=-1)
        return dist.argmin(dim=1)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def sample(self, batch: dict[str, torch.Tensor], steps: int, noise_n: torch.Tensor | None = None,
               inference_t: int | None = None, extra_xy: torch.Tensor | None = None) -> SampleOutput:
        """Truncated DDIM from the hybrid anchors. `noise_n` (B, M, 4, 2) is the standard normal draw
        of each scene (zeros when None); the samples start at `inference_t` (config default).
        `extra_xy` (B, E, 8, 2): other candidates (e.g. rule-based proposals) whose learned sub-scores
        come from the same head call as the modes' (one call instead of two at batch 1)."""
        ctx = self.encode(batch)
        anchors, _ = self.hybrid_anchors(ctx)
        start = self.config.diffusion.inference_t if inference_t is None else inference_t
        ts = self.scheduler.inference_timesteps(start, steps)
        noise = torch.zeros_like(anchors) if noise_n is None else noise_n.to(anchors)
        x = self.scheduler.add_noise(anchors, noise, ts[0])
        b = x.shape[0]
        for i, t in enumerate(ts):
            out = self.decode(ctx, x, torch.full((b,), t, device=x.device, dtype=torch.long))[-1]
            x = self.scheduler.step(out.coeffs_n, t, x, ts[i + 1] if i + 1 < len(ts) else -1)
        poses = self.poses(x, ctx)
        scores = out.logit.softmax(dim=-1) if self.config.loss.score == "ce" else out.logit.sigmoid()
        sub = extra = None
        if self.subscore_head is not None:
            cand = poses[..., :2] if extra_xy is None else torch.cat([poses[..., :2], extra_xy.to(poses)], dim=1)
            sub = self.subscore_logits(ctx, cand).sigmoid()
            sub, extra = sub[:, :poses.shape[1]], (None if extra_xy is None else sub[:, poses.shape[1]:])
        prior = self.imitation_prior(scores, self.points(anchors, ctx))
        return SampleOutput(poses, scores, self.poses(anchors, ctx), sub, self.selection_score(prior, sub),
                            ctx.forecast, ctx, extra)

    def imitation_prior(self, scores: torch.Tensor, anchor_xy: torch.Tensor) -> torch.Tensor:
        """The imitation score the selection reads (B, M). With static positives (`loss.positive: static`)
        the mode score is a distribution over the static anchors (manoeuvre clusters): static modes keep
        theirs, renormalised, and each dynamic mode takes the score of the static anchor nearest to its own
        anchor (mean distance over the poses), so dynamic modes compete on the learned sub-scores."""
        k = self.config.anchors.num_static
        if self.config.loss.positive != "static" or scores.shape[1] == k:
            return scores
        static = scores[:, :k] / scores[:, :k].sum(dim=1, keepdim=True).clamp(min=1e-9)
        dist = (anchor_xy[:, k:, None] - anchor_xy[:, None, :k]).norm(dim=-1).mean(dim=-1)     # (B, H, K)
        return torch.cat([static, static.gather(1, dist.argmin(dim=-1))], dim=1)

    def selection_score(self, scores: torch.Tensor, subscores: torch.Tensor | None) -> torch.Tensor:
        """The score the model's top mode is chosen by (`SelectionConfig`), from the imitation prior."""
        sel = self.config.selection
        offset = torch.zeros(scores.shape[1], device=scores.device)
        offset[self.config.anchors.num_static:] = sel.dynamic_log_offset
        if sel.rule == "imitation" or subscores is None:
            return scores * offset.exp()
        return (sel.imitation_weight * scores.clamp(min=1e-6).log() + predicted_epdms(subscores).clamp(min=1e-6).log()
                + offset)


def box_probe_points(xy_m: torch.Tensor, size_m: torch.Tensor) -> torch.Tensor:
    """The 4 corners and the centre of the ego box (B, C, 8, 5, 2) at each pose of candidates (B, C, 8, 2),
    heading along the step that ends at the pose (the origin prepended; held below 0.2 m)."""
    prev = torch.cat([torch.zeros_like(xy_m[..., :1, :]), xy_m[..., :-1, :]], dim=-2)
    step = xy_m - prev
    raw = torch.atan2(step[..., 1], step[..., 0])
    moving = step.norm(dim=-1) >= 0.2
    idx = torch.where(moving, torch.arange(POSES, device=xy_m.device), torch.full_like(raw, -1, dtype=torch.long))
    last = idx.cummax(dim=-1).values
    heading = torch.where(last >= 0, raw.gather(-1, last.clamp(min=0)), torch.zeros_like(raw))
    c, s = heading.cos()[..., None], heading.sin()[..., None]
    half_l = size_m[:, None, None, 0:1] / 2
    half_w = size_m[:, None, None, 1:2] / 2
    lon = torch.tensor([1.0, 1.0, -1.0, -1.0, 0.0], device=xy_m.device) * half_l
    lat = torch.tensor([1.0, -1.0, -1.0, 1.0, 0.0], device=xy_m.device) * half_w
    x = xy_m[..., 0:1] + lon * c - lat * s
    y = xy_m[..., 1:2] + lon * s + lat * c
    return torch.stack([x, y], dim=-1)


def draw_candidates(batch: dict[str, torch.Tensor], n: int):
    """`n` random candidates per sample (valid ones first) of the cached sub-score targets."""
    xy, scores, mask = batch["cand_xy"], batch["cand_scores"], batch["cand_mask"]
    if n >= xy.shape[1]:
        return xy, scores, mask
    key = torch.rand(mask.shape, device=xy.device) - mask.float()
    idx = key.argsort(dim=1)[:, :n]
    return (xy.gather(1, idx[..., None, None].expand(-1, -1, *xy.shape[2:])),
            scores.gather(1, idx[..., None].expand(-1, -1, scores.shape[-1])), mask.gather(1, idx))


def pose_l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean over the 8 poses of |dx| + |dy| (m), reduced over the last two dims."""
    d = (pred - target).abs()
    return (d[..., 0] + d[..., 1]).mean(dim=-1)


def score_loss_fn(logits: torch.Tensor, positive: torch.Tensor, kind: str) -> torch.Tensor:
    if kind == "ce":
        return F.cross_entropy(logits, positive)
    target = F.one_hot(positive, logits.shape[1]).float()
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    alpha = 0.25 * target + 0.75 * (1 - target)
    return (alpha * (1 - p_t) ** 2 * ce).sum(dim=1).mean()


