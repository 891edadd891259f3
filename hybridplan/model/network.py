"""The AnchDrive network: encoders, dynamic anchor heads, hybrid anchors and the diffusion decoder.

Trajectories are (8, 3) poses (x, y in metres, heading in rad) at 0.5 .. 4 s in the ego frame;
the diffusion runs on x, y normalised to [-1, 1] (`TrajectoryNorm`), headings are regressed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from hybridplan.model.anchors import TrajectoryNorm
from hybridplan.model.config import ModelConfig
from hybridplan.model.diffusion import DDIMScheduler
from hybridplan.model.encoders import (CommandEncoder, EgoEncoder, MapEncoder, ObjectEncoder, RasterBEVEncoder,
                                       mlp)

POSES = 8
SINE_FREQS = 8
OFFSET_SCALE = 0.25
"""Decoder offsets are predicted in units of 1/4 of the normalised range (≈ 10 m in x)."""


@dataclass
class Context:
    """Encoded scene. Key padding masks are True where a token is padding (a learned null token
    is always present, so no query attends to nothing)."""

    bev_map: torch.Tensor       # (B, d, H', W')
    bev_tokens: torch.Tensor    # (B, H'W', d) with positions
    objects: torch.Tensor       # (B, 1 + No, d)
    objects_pad: torch.Tensor   # (B, 1 + No)
    map: torch.Tensor           # (B, 1 + Nm, d)
    map_pad: torch.Tensor       # (B, 1 + Nm)
    command: torch.Tensor       # (B, 2, d): command embedding and a null token
    ego_tokens: torch.Tensor    # (B, 2, d): ego status and command
    ego: torch.Tensor           # (B, d)


@dataclass
class LayerOutput:
    xy_n: torch.Tensor      # (B, M, 8, 2) normalised clean-sample prediction
    heading: torch.Tensor   # (B, M, 8) rad
    logit: torch.Tensor     # (B, M) mode score logits


def sine_embed(x: torch.Tensor, freqs: int = SINE_FREQS) -> torch.Tensor:
    """Sin/cos features of values in about [-1, 1] at frequencies π·2^k, k < freqs (last dim grows ×2·freqs)."""
    f = math.pi * (2.0 ** torch.arange(freqs, device=x.device, dtype=x.dtype))
    a = x[..., None] * f
    return torch.cat([a.sin(), a.cos()], dim=-1).flatten(-2)


def timestep_embed(t: torch.Tensor, d: int) -> torch.Tensor:
    half = d // 2
    f = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    a = t.float()[:, None] * f[None]
    return torch.cat([a.sin(), a.cos()], dim=-1)


class Attention(nn.Module):
    """Multi-head attention (batch first) with a key padding mask (True = padding); lighter per call
    than `nn.MultiheadAttention` at batch 1. Every key set holds an unmasked token, so no row is empty."""

    def __init__(self, d: int, heads: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.dropout = dropout
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)

    def forward(self, query, keys, key_padding_mask=None):
        b, nq, d = query.shape
        h = self.heads
        q = self.q(query).view(b, nq, h, d // h).transpose(1, 2)
        k, v = self.kv(keys).view(b, keys.shape[1], 2, h, d // h).permute(2, 0, 3, 1, 4)
        w = (q @ k.transpose(-1, -2)) * (d // h) ** -0.5
        if key_padding_mask is not None:
            w = w.masked_fill(key_padding_mask[:, None, None, :], float("-inf"))
        w = w.softmax(dim=-1)
        if self.training and self.dropout > 0:
            w = F.dropout(w, self.dropout)
        o = w @ v
        return self.out(o.transpose(1, 2).reshape(b, nq, d))


def _mha(d: int, heads: int, dropout: float) -> Attention:
    return Attention(d, heads, dropout)


class DynamicAnchorGenerator(nn.Module):
    """One query per head (from the ego status) attends to its stream; the queries are fused by
    self-attention; a separate MLP per head then regresses one (8, 3) anchor."""

    def __init__(self, heads: list[str], d: int, num_heads: int, ffn_mult: int, dropout: float):
        super().__init__()
        self.heads = list(heads)
        self.query = nn.Parameter(torch.randn(len(heads), d) * 0.02)
        self.attn = nn.ModuleDict({h: _mha(d, num_heads, dropout) for h in heads})
        self.attn_norm = nn.ModuleDict({h: nn.LayerNorm(d) for h in heads})
        self.fuse = _mha(d, num_heads, dropout)
        self.fuse_norm = nn.LayerNorm(d)
        self.ffn = mlp([d, d * ffn_mult, d])
        self.ffn_norm = nn.LayerNorm(d)
        self.out = nn.ModuleDict({h: mlp([d, d, POSES * 3]) for h in heads})

    def forward(self, ctx: Context) -> torch.Tensor:
        """→ (B, H, 8, 3): normalised x, y and heading (rad) per head."""
        streams = {"bev": (ctx.bev_tokens, None), "objects": (ctx.objects, ctx.objects_pad),
                   "map": (ctx.map, ctx.map_pad), "command": (ctx.command, None)}
        qs = []
        for i, h in enumerate(self.heads):
            keys, pad = streams[h]
            q = ctx.ego[:, None] + self.query[i]
            qs.append(self.attn_norm[h](q + self.attn[h](q, keys, key_padding_mask=pad)))
        q = torch.cat(qs, dim=1)
        q = self.fuse_norm(q + self.fuse(q, q))
        q = self.ffn_norm(q + self.ffn(q))
        out = torch.stack([self.out[h](q[:, i]) for i, h in enumerate(self.heads)], dim=1)
        return out.view(q.shape[0], len(self.heads), POSES, 3)


class DecoderLayer(nn.Module):
    """BEV sampled at the trajectory points, self-attention over modes, cross-attention to objects,
    map and ego, FFN, FiLM by the timestep; heads give x, y offsets, headings and a score."""

    def __init__(self, d: int, num_heads: int, ffn_mult: int, dropout: float):
        super().__init__()
        self.bev_proj = nn.Linear(POSES * d, d)
        self.self_attn = _mha(d, num_heads, dropout)
        self.obj_attn = _mha(d, num_heads, dropout)
        self.map_attn = _mha(d, num_heads, dropout)
        self.ego_attn = _mha(d, num_heads, dropout)
        self.norms = nn.ModuleList([nn.LayerNorm(d) for _ in range(6)])
        self.ffn = mlp([d, d * ffn_mult, d])
        self.film = nn.Linear(d, 2 * d)
        self.offset = mlp([d, d, POSES * 3])
        self.score = mlp([d, d, 1])

    def forward(self, q, bev_samples, ctx: Context, t_emb):
        b, m, _ = q.shape
        n = self.norms
        q = n[0](q + self.bev_proj(bev_samples))
        q = n[1](q + self.self_attn(q, q))
        q = n[2](q + self.obj_attn(q, ctx.objects, key_padding_mask=ctx.objects_pad))
        q = n[3](q + self.map_attn(q, ctx.map, key_padding_mask=ctx.map_pad))
        q = n[4](q + self.ego_attn(q, ctx.ego_tokens))
        q = n[5](q + self.ffn(q))
        scale, shift = self.film(t_emb).chunk(2, dim=-1)
        q = q * (1 + scale[:, None]) + shift[:, None]
        return q, self.offset(q).view(b, m, POSES, 3), self.score(q).squeeze(-1)


class AnchDriveNet(nn.Module):
    def __init__(self, config: ModelConfig, static_anchors_xyh: torch.Tensor):
        super().__init__()
        self.config = config
        net, feat = config.network, config.features
        d = net.d_model
        k = config.anchors.num_static
        if tuple(static_anchors_xyh.shape) != (k, POSES, 3):
            raise ValueError(f"static anchors: expected shape ({k}, {POSES}, 3), got {tuple(static_anchors_xyh.shape)}")
        self.register_buffer("static_anchors", static_anchors_xyh.float().clone())
        self.traj_norm = TrajectoryNorm(config.norm)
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
        self.heads = list(config.anchors.dynamic_heads)
        self.dynamic = (DynamicAnchorGenerator(self.heads, d, net.num_heads, net.ffn_mult, net.dropout)
                        if self.heads else None)
        self.query = mlp([POSES * 2 * 2 * SINE_FREQS, d, d])
        self.source = nn.Embedding(1 + len(self.heads), d)
        self.time = mlp([d, d, d])
        self.layers = nn.ModuleList([DecoderLayer(d, net.num_heads, net.ffn_mult, net.dropout)
                                     for _ in range(net.decoder_layers)])
        self.register_buffer("source_ids", torch.tensor([0] * k + list(range(1, 1 + len(self.heads)))),
                             persistent=False)

    @property
    def anchor_sources(self) -> tuple[str, ...]:
        return ("static",) * self.config.anchors.num_static + tuple(self.heads)

    def encode(self, batch: dict[str, torch.Tensor]) -> Context:
        bev_map = self.bev(batch)
        b, d = bev_map.shape[:2]
        bev_tokens = bev_map.flatten(2).transpose(1, 2) + self.bev_pos[:, : bev_map.shape[2] * bev_map.shape[3]]
        null = self.null_tokens[None].expand(b, -1, -1)
        valid = torch.ones(b, 1, dtype=torch.bool, device=bev_map.device)
        objects = torch.cat([null[:, :1], self.objects(batch["objects"])], dim=1)
        objects_pad = ~torch.cat([valid, batch["objects_mask"]], dim=1)
        map_tokens = torch.cat([null[:, 1:2], self.map(batch["map_points"], batch["map_type"])], dim=1)
        map_pad = ~torch.cat([valid, batch["map_mask"]], dim=1)
        ego = self.ego(batch["ego"])
        cmd = self.command(batch["command"])
        return Context(bev_map, bev_tokens, objects, objects_pad, map_tokens, map_pad,
                       torch.stack([cmd, null[:, 2]], dim=1), torch.stack([ego, cmd], dim=1), ego)

    def dynamic_anchors(self, ctx: Context) -> torch.Tensor:
        """(B, H, 8, 3) dynamic anchors in metres / rad."""
        out = self.dynamic(ctx)
        return torch.cat([self.traj_norm.denormalise(out[..., :2]), out[..., 2:]], dim=-1)

    def hybrid_anchors(self, ctx: Context) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Static anchors followed by the dynamic ones: (B, M, 8, 3), and the dynamic part alone."""
        b = ctx.ego.shape[0]
        static = self.static_anchors[None].expand(b, -1, -1, -1)
        if self.dynamic is None:
            return static, None
        dyn = self.dynamic_anchors(ctx)
        return torch.cat([static, dyn], dim=1), dyn

    def _bev_grid(self, xy_m: torch.Tensor) -> torch.Tensor:
        gx = 2 * (xy_m[..., 0] - self.bev_x_min_m) / self.bev_extent_m - 1
        gy = 2 * (self.bev_y_max_m - xy_m[..., 1]) / self.bev_extent_m - 1
        return torch.stack([gx, gy], dim=-1)

    def decode(self, ctx: Context, xy_n: torch.Tensor, t: torch.Tensor) -> list[LayerOutput]:
        """Predict the clean sample from noisy normalised x, y (B, M, 8, 2) at timesteps t (B,)."""
        b, m = xy_n.shape[:2]
        q = self.query(sine_embed(xy_n).flatten(-2)) + self.source(self.source_ids[:m])[None]
        t_emb = self.time(timestep_embed(t, q.shape[-1]))
        outs = []
        cur = xy_n
        for layer in self.layers:
            grid = self._bev_grid(self.traj_norm.denormalise(cur))
            samples = F.grid_sample(ctx.bev_map, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
            samples = samples.permute(0, 2, 3, 1).reshape(b, m, -1)
            q, offset, logit = layer(q, samples, ctx, t_emb)
            new = cur + OFFSET_SCALE * offset[..., :2]
            outs.append(LayerOutput(new, offset[..., 2], logit))
            cur = new.detach()
        return outs

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Training loss on a batch with targets: (total, named parts)."""
        lc = self.config.loss
        ctx = self.encode(batch)
        gt = batch["future_xyh"].float()
        parts: dict[str, torch.Tensor] = {}
        total = gt.new_zeros(())
        anchors, dyn = self.hybrid_anchors(ctx)
        if dyn is not None:
            err = pose_l1(dyn, gt[:, None], lc.heading_weight)
            parts["dyn_wta"] = err.min(dim=1).values.mean()
            parts["dyn_all"] = err.mean()
            total = total + lc.dynamic_wta_weight * parts["dyn_wta"] + lc.dynamic_all_weight * parts["dyn_all"]
            anchors = anchors.detach()
        pos = (anchors[..., :2] - gt[:, None, :, :2]).norm(dim=-1).mean(dim=-1).argmin(dim=1)
        b = gt.shape[0]
        x0 = self.traj_norm.normalise(anchors[..., :2])
        t = torch.randint(0, self.config.diffusion.train_max_t, (b,), device=gt.device)
        xt = self.scheduler.add_noise(x0, torch.randn_like(x0), t).clamp(-1, 1)
        rows = torch.arange(b, device=gt.device)
        score_loss = gt.new_zeros(())
        traj_loss = gt.new_zeros(())
        for out in self.decode(ctx, xt, t):
            pred = torch.cat([self.traj_norm.denormalise(out.xy_n[rows, pos]), out.heading[rows, pos, :, None]], -1)
            traj_loss = traj_loss + pose_l1(pred, gt, lc.heading_weight).mean()
            score_loss = score_loss + score_loss_fn(out.logit, pos, lc.score)
        parts["traj"] = traj_loss
        parts["score"] = score_loss
        total = total + lc.traj_weight * traj_loss + lc.score_weight * score_loss
        return total, {k: v.detach() for k, v in parts.items()}

    @torch.no_grad()
    def sample(self, batch: dict[str, torch.Tensor], steps: int, generator: torch.Generator | None = None):
        """Truncated DDIM from the hybrid anchors → (trajectories (B, M, 8, 3), scores (B, M), anchors).

        One noise draw (M, 8, 2) is shared by every scene of the batch, so a scene's result does not
        depend on the batch it is in.
        """
        ctx = self.encode(batch)
        anchors, _ = self.hybrid_anchors(ctx)
        x0 = self.traj_norm.normalise(anchors[..., :2])
        ts = self.scheduler.inference_timesteps(self.config.diffusion.inference_t, steps)
        noise = torch.randn(x0.shape[1:], generator=generator, device=x0.device, dtype=x0.dtype).expand_as(x0)
        x = self.scheduler.add_noise(x0, noise, ts[0]).clamp(-1, 1)
        b = x.shape[0]
        for i, t in enumerate(ts):
            out = self.decode(ctx, x, torch.full((b,), t, device=x.device, dtype=torch.long))[-1]
            x = self.scheduler.step(out.xy_n, t, x, ts[i + 1] if i + 1 < len(ts) else -1)
        traj = torch.cat([self.traj_norm.denormalise(x), out.heading[..., None]], dim=-1)
        scores = out.logit.softmax(dim=-1) if self.config.loss.score == "ce" else out.logit.sigmoid()
        return traj, scores, anchors


def pose_l1(pred: torch.Tensor, target: torch.Tensor, heading_weight: float) -> torch.Tensor:
    """Mean over the 8 poses of |dx| + |dy| + w·|dheading| (m), reduced over the last two dims."""
    d = (pred - target).abs()
    return (d[..., 0] + d[..., 1] + heading_weight * d[..., 2]).mean(dim=-1)


def score_loss_fn(logits: torch.Tensor, positive: torch.Tensor, kind: str) -> torch.Tensor:
    if kind == "ce":
        return F.cross_entropy(logits, positive)
    target = F.one_hot(positive, logits.shape[1]).float()
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    alpha = 0.25 * target + 0.75 * (1 - target)
    return (alpha * (1 - p_t) ** 2 * ce).sum(dim=1).mean()
