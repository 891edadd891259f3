"""Open-loop plan metrics: ADE, FDE at 4 s, min-over-modes FDE and box collisions with recorded agents."""

from __future__ import annotations

import torch


def box_corners(xyh: torch.Tensor, length: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """Corners (..., 4, 2) of oriented boxes centred at xyh[..., :2] with heading xyh[..., 2]."""
    c, s = xyh[..., 2].cos(), xyh[..., 2].sin()
    fx, fy = c * length / 2, s * length / 2
    lx, ly = -s * width / 2, c * width / 2
    sx = torch.tensor([1.0, 1.0, -1.0, -1.0], device=xyh.device)
    sy = torch.tensor([1.0, -1.0, -1.0, 1.0], device=xyh.device)
    x = xyh[..., None, 0] + sx * fx[..., None] + sy * lx[..., None]
    y = xyh[..., None, 1] + sx * fy[..., None] + sy * ly[..., None]
    return torch.stack([x, y], dim=-1)


def boxes_overlap(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Separating-axis test of convex quads a, b (..., 4, 2) (broadcast) → bool (...)."""
    overlap = None
    for quad in (a, b):
        edges = quad[..., [1, 2], :] - quad[..., [0, 1], :]
        axes = torch.stack([-edges[..., 1], edges[..., 0]], dim=-1)
        pa = (a[..., None, :, :] * axes[..., :, None, :]).sum(-1)
        pb = (b[..., None, :, :] * axes[..., :, None, :]).sum(-1)
        sep = (pa.amax(-1) < pb.amin(-1)) | (pb.amax(-1) < pa.amin(-1))
        ok = ~sep.any(-1)
        overlap = ok if overlap is None else overlap & ok
    return overlap


def plan_metrics(plan_xyh: torch.Tensor, modes_xy: torch.Tensor, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Per-sample metrics of a chosen plan (B, 8, 3) and all modes (B, M, 8, 2) against the targets.

    Returns ade_m, fde_m, min_fde_m (B,) and collision (B,) bool: the ego box (size from the ego
    features) at any pose time overlaps a recorded agent box valid at that time.
    """
    gt = batch["future_xyh"].float()
    d = (plan_xyh[..., :2] - gt[..., :2]).norm(dim=-1)
    min_fde = (modes_xy[:, :, -1] - gt[:, None, -1, :2]).norm(dim=-1).amin(dim=1)
    ego_len = batch["ego"][:, 20] * 5.0
    ego_wid = batch["ego"][:, 21] * 2.0
    ego = box_corners(plan_xyh, ego_len[:, None], ego_wid[:, None])                 # (B, 8, 4, 2)
    boxes = batch["agent_boxes"]                                                    # (B, A, 8, 4)
    size = batch["agent_size"]
    agents = box_corners(boxes[..., :3], size[:, :, None, 0], size[:, :, None, 1])  # (B, A, 8, 4, 2)
    hit = boxes_overlap(ego[:, None], agents) & (boxes[..., 3] > 0.5) & batch["agent_mask"][:, :, None]
    return {"ade_m": d.mean(dim=1), "fde_m": d[:, -1], "min_fde_m": min_fde, "collision": hit.flatten(1).any(dim=1)}


def constant_velocity_plan(batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Constant-velocity extrapolation along the ego heading at the t0 speed → (B, 8, 3)."""
    speed = batch["ego"][:, 15] * 10.0
    t = torch.arange(1, 9, dtype=torch.float32, device=speed.device) * 0.5
    x = speed[:, None] * t
    return torch.stack([x, torch.zeros_like(x), torch.zeros_like(x)], dim=-1)
