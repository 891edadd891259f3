"""Heads on the sparse branch: agent interaction + multimodal forecasts, and learned EPDMS sub-scores.

Agent forecasts live in each agent's own frame at t0 (x along its heading) in the same smooth
basis as the ego's plans (`basis`): constant velocity along the heading plus a residual, so a
forecast is smooth and starts at the agent's box with its speed. The sub-score head judges any
candidate trajectory of the ego from the BEV under its points, the map, the ego status and the
time-aligned distances to the agents' forecasts.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from hybridplan.model.basis import TrajectoryBasis
from hybridplan.model.encoders import mlp
from hybridplan.model.features import POSITION_SCALE_M, RULE_KEY
from hybridplan.metrics import GATES, WEIGHTED, Metric
from hybridplan.model.layers import CrossAttention, FeedForward, sine_embed
from hybridplan.scene import AgentType

SUBSCORE_METRICS = (*GATES, *(m for m in WEIGHTED if m is not Metric.EC))
"""What the sub-score head predicts, in this order: every eval-mode sub-score but EC, which needs the
plan of 0.5 s earlier."""
SUBSCORE_NAMES = tuple(m.name for m in SUBSCORE_METRICS)
POINT_SCALE_M = (50.0, 25.0)
"""Trajectory points are divided by these (x, y) before their sine embedding."""
_TYPES = slice(8, 8 + len(AgentType))


@dataclass
class AgentState:
    """Agent t0 state decoded from the object tokens' features (ego frame)."""

    xy_m: torch.Tensor        # (B, N, 2)
    heading_rad: torch.Tensor  # (B, N)
    speed_mps: torch.Tensor   # (B, N) along the heading
    size_m: torch.Tensor      # (B, N, 2) length, width

    @classmethod
    def from_objects(cls, objects: torch.Tensor) -> "AgentState":
        heading = torch.atan2(objects[..., 3], objects[..., 2])
        vel = objects[..., 6:8] * 10.0
        speed = vel[..., 0] * heading.cos() + vel[..., 1] * heading.sin()
        size = torch.stack([objects[..., 4] * 5.0, objects[..., 5] * 2.0], dim=-1)
        return cls(objects[..., 0:2] * POSITION_SCALE_M, heading, speed, size)

    def to_ego(self, xy_agent: torch.Tensor) -> torch.Tensor:
        """Agent-frame points (B, N, ..., 2) → ego frame."""
        extra = xy_agent.dim() - 3
        c = self.heading_rad.cos().view(*self.heading_rad.shape, *([1] * extra))
        s = self.heading_rad.sin().view(*self.heading_rad.shape, *([1] * extra))
        x, y = xy_agent[..., 0], xy_agent[..., 1]
        origin = self.xy_m.view(*self.xy_m.shape[:2], *([1] * extra), 2)
        return torch.stack([c * x - s * y, s * x + c * y], dim=-1) + origin

    def to_agent(self, xy_ego: torch.Tensor) -> torch.Tensor:
        """Ego-frame points (B, N, ..., 2) → each agent's frame."""
        extra = xy_ego.dim() - 3
        c = self.heading_rad.cos().view(*self.heading_rad.shape, *([1] * extra))
        s = self.heading_rad.sin().view(*self.heading_rad.shape, *([1] * extra))
        d = xy_ego - self.xy_m.view(*self.xy_m.shape[:2], *([1] * extra), 2)
        return torch.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], dim=-1)


class AgentInteraction(nn.Module):
    """Object tokens attend to each other, to the map and to the BEV cells (`layers` times)."""

    def __init__(self, d: int, heads: int, ffn_mult: int, dropout: float, layers: int):
        super().__init__()
        self.layers = nn.ModuleList([nn.ModuleList([CrossAttention(d, heads, dropout), CrossAttention(d, heads, dropout),
                                                    CrossAttention(d, heads, dropout), FeedForward(d, ffn_mult, dropout)])
                                     for _ in range(layers)])

    def forward(self, objects, objects_pad, map_tokens, map_pad, bev_tokens):
        x = objects
        for self_attn, map_attn, bev_attn, ffn in self.layers:
            x = self_attn(x, x, key_padding_mask=objects_pad)
            x = map_attn(x, map_tokens, key_padding_mask=map_pad)
            x = bev_attn(x, bev_tokens)
            x = ffn(x)
        return x


@dataclass
class Forecast:
    """Multimodal agent futures at the 8 pose times, ego frame."""

    xy_m: torch.Tensor        # (B, N, K, 8, 2)
    coeffs_n: torch.Tensor    # (B, N, K, 4, 2) normalised residual coefficients, agent frame
    logits: torch.Tensor      # (B, N, K)
    agents: AgentState

    @property
    def probs(self) -> torch.Tensor:
        return self.logits.softmax(dim=-1)


class ForecastHead(nn.Module):
    """K modes of residual coefficients (agent frame) and their logits per object token, added to a
    base: constant velocity along the agent's heading, or (`base="lane_following"`) the rule's
    lane-following forecast of the agent, given at the pose times in the ego frame."""

    def __init__(self, d: int, modes: int, base: str = "constant_velocity"):
        super().__init__()
        self.modes = modes
        self.base = base
        self.coeffs = mlp([d, d, modes * 8])
        self.logit = mlp([d, d, modes])

    def forward(self, tokens: torch.Tensor, objects: torch.Tensor, basis: TrajectoryBasis, scale: torch.Tensor,
                rule_xy: torch.Tensor | None = None):
        b, n, _ = tokens.shape
        coeffs_n = self.coeffs(tokens).view(b, n, self.modes, 4, 2)
        agents = AgentState.from_objects(objects)
        if self.base == "lane_following":
            if rule_xy is None:
                raise ValueError(f"{RULE_KEY}: a lane-following forecast base needs the rule forecasts in the batch")
            residual = torch.einsum("kj,...jd->...kd", basis.q, coeffs_n * scale)
            local = agents.to_agent(rule_xy[:, :n])[:, :, None] + residual            # (B, N, K, 8, 2)
        else:
            local = basis.points(coeffs_n * scale, agents.speed_mps[..., None])
        return Forecast(agents.to_ego(local), coeffs_n, self.logit(tokens), agents)


def forecast_loss(forecast: Forecast, agent_boxes: torch.Tensor, objects_mask: torch.Tensor,
                  median_weight: float = 1.0) -> torch.Tensor:
    """Winner-takes-all L1 (mean over valid poses, |dx| + |dy|) over modes plus cross-entropy on the
    winning mode, plus `median_weight` × the L1 of mode 0 alone (so mode 0 is the conditional median,
    the best single forecast), over object slots with a recorded future; `agent_boxes` (B, A ≥ N, 8, 4)."""
    n = forecast.xy_m.shape[1]
    gt = agent_boxes[:, :n]
    valid = (gt[..., 3] > 0.5) & objects_mask[..., None]                          # (B, N, 8)
    err = (forecast.xy_m - gt[:, :, None, :, :2]).abs().sum(-1)                   # (B, N, K, 8)
    count = valid.sum(-1)
    ade = (err * valid[:, :, None]).sum(-1) / count.clamp(min=1)[..., None]       # (B, N, K)
    best = ade.argmin(dim=-1)
    use = count > 0
    if not use.any():
        return forecast.logits.sum() * 0.0
    wta = ade.gather(-1, best[..., None]).squeeze(-1)[use].mean()
    ce = F.cross_entropy(forecast.logits[use], best[use])
    return wta + ce + median_weight * ade[..., 0][use].mean()


class SubScoreHead(nn.Module):
    """Per candidate: sigmoid logits of NC, DAC, DDC, TLC, EP, TTC, LK, HC.

    The query embeds the candidate's points; it reads the BEV under those points, the map channels
    of the raster at full resolution under the ego box's corners (map probes: what DAC and TLC
    judge), the map tokens and the ego status, and a pooled embedding of its time-aligned distances to every agent's forecast
    (the most likely mode and the nearest mode at each pose time), with the agents' size and type.
    """

    PAIR_DIM = 2 * 9 + 2 + len(AgentType)

    def __init__(self, d: int, heads: int, ffn_mult: int, dropout: float):
        super().__init__()
        self.query = mlp([8 * 2 * 2 * 8, d, d])
        self.bev_proj = nn.Linear(8 * d, d)
        self.probe = mlp([8 * 5 * 6, d, d])
        self.bev_norm = nn.LayerNorm(d)
        self.pair = mlp([self.PAIR_DIM, d, d])
        self.pair_norm = nn.LayerNorm(d)
        self.map_attn = CrossAttention(d, heads, dropout)
        self.ego_attn = CrossAttention(d, heads, dropout)
        self.ffn = FeedForward(d, ffn_mult, dropout)
        self.out = mlp([d, d, len(SUBSCORE_NAMES)])

    def forward(self, cand_xy: torch.Tensor, bev_samples: torch.Tensor, probes: torch.Tensor,
                forecast_xy: torch.Tensor, forecast_probs: torch.Tensor, objects: torch.Tensor, objects_mask: torch.Tensor,
                map_tokens, map_pad, ego_tokens) -> torch.Tensor:
        """cand_xy (B, C, 8, 2); bev_samples (B, C, 8·d); probes (B, C, 8·5·6): the map channels under the ego
        box's corners and centre at each pose; forecast_xy (B, N, K, 8, 2) and probs (B, N, K)."""
        scale = cand_xy.new_tensor(POINT_SCALE_M)
        q = self.query(sine_embed(cand_xy / scale).flatten(-2))
        q = self.bev_norm(q + self.bev_proj(bev_samples) + self.probe(probes))
        q = self.pair_norm(q + self._agents(cand_xy, forecast_xy, forecast_probs, objects, objects_mask))
        q = self.map_attn(q, map_tokens, key_padding_mask=map_pad)
        q = self.ego_attn(q, ego_tokens)
        return self.out(self.ffn(q))

    def _agents(self, cand_xy, forecast_xy, probs, objects, objects_mask) -> torch.Tensor:
        b, c = cand_xy.shape[:2]
        n, k = forecast_xy.shape[1:3]
        start = objects[..., 0:2] * POSITION_SCALE_M                                    # (B, N, 2)
        traj = torch.cat([start[:, :, None, None].expand(b, n, k, 1, 2), forecast_xy], dim=3)   # (B, N, K, 9, 2)
        ego = torch.cat([cand_xy.new_zeros(b, c, 1, 2), cand_xy], dim=2)                # (B, C, 9, 2)
        d_likely, d_near = pair_distances(ego, traj, probs.argmax(dim=-1))
        attrs = torch.cat([objects[..., 4:6], objects[..., _TYPES]], dim=-1)             # (B, N, 2 + types)
        feats = torch.cat([d_likely / 10.0, d_near / 10.0, attrs[:, None].expand(b, c, n, attrs.shape[-1])], dim=-1)
        emb = self.pair(feats)                                                          # (B, C, N, d)
        emb = emb.masked_fill(~objects_mask[:, None, :, None], float("-inf")).amax(dim=2)
        return torch.where(torch.isfinite(emb), emb, torch.zeros_like(emb))


def pair_distances(ego_xy: torch.Tensor, agent_xy: torch.Tensor, likely: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Distances (m) at each of S steps between C ego paths (B, C, S, 2) and N agents' K modes
    (B, N, K, S, 2): to each agent's mode `likely` (B, N), and to its nearest mode, both (B, C, N, S).
    The (B, C, N·K, S) tensors of the nearest mode are the largest of the network's pass, so x and y
    are taken apart there (contiguous inputs; a norm over a last dimension of 2 is several times
    slower), and the squared distance has a floor that keeps sqrt's gradient finite where a padded slot
    sits on a path point. The likely mode's distances, K times fewer, keep the norm (their values stay
    bit-identical to the earlier code)."""
    b, c, s = ego_xy.shape[:3]
    n, k = agent_xy.shape[1:3]
    chosen = agent_xy.gather(2, likely[:, :, None, None, None].expand(b, n, 1, s, 2)).squeeze(2)     # (B, N, S, 2)
    d_likely = (ego_xy[:, :, None] - chosen[:, None]).norm(dim=-1)
    ex, ey = ego_xy.unbind(-1)                                                       # (B, C, S)
    ax, ay = agent_xy.permute(0, 4, 1, 2, 3).flatten(2, 3).unbind(1)                 # (B, N·K, S)
    dx, dy = ex[:, :, None] - ax[:, None], ey[:, :, None] - ay[:, None]              # (B, C, N·K, S)
    d_near = torch.addcmul(dx * dx, dy, dy).view(b, c, n, k, s).amin(dim=3).clamp_min(1e-12).sqrt()
    return d_likely, d_near


def subscore_loss(logits: torch.Tensor, targets: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy over the sub-scores of valid candidates (targets in [0, 1])."""
    bce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none").mean(-1)
    return (bce * mask).sum() / mask.sum().clamp(min=1)


def predicted_epdms(probs: torch.Tensor, weights=(5.0, 5.0, 2.0, 2.0)) -> torch.Tensor:
    """The EPDMS formula over predicted sub-scores (..., 8) in `SUBSCORE_NAMES` order: the product of
    NC, DAC, DDC, TLC times the weighted mean of EP, TTC, LK, HC (EC needs a previous plan: left out)."""
    gates = probs[..., 0:4].prod(dim=-1)
    w = probs.new_tensor(weights)
    return gates * (probs[..., 4:8] * w).sum(-1) / w.sum()

