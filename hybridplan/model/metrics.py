"""Open-loop plan metrics: ADE, FDE at 4 s, min-over-modes FDE and box collisions with recorded agents."""

from __future__ import annotations

import torch


def box_corners(xyh: torch.Tensor, length: torch.Tensor, width: torch.Tensor) -> torch.Tensor:
    """Corners (..., 4, 2) of oriented boxes centred at xyh[..., :2] with heading xyh[..., 2]: the torch twin
    of `hybridplan.geometry.box_corners`, same corner order (tested equal in tests/test_twins.py)."""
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


def jerk_proxy(xy_m: torch.Tensor, reduce: bool = True) -> torch.Tensor:
    """Jerk proxy of plans (B, 8, 2) at 0.5 s (the origin prepended): the norm of the third finite
    difference / 0.5³ at the 6 interior poses (m/s³); `reduce` gives its RMS over everything."""
    p = torch.cat([xy_m.new_zeros(xy_m.shape[0], 1, 2), xy_m], dim=1)
    norms = (torch.diff(p, n=3, dim=1) / 0.5 ** 3).norm(dim=-1)
    return norms.pow(2).mean().sqrt() if reduce else norms


def forecast_metrics(forecast_xy: torch.Tensor, probs: torch.Tensor, agent_boxes: torch.Tensor,
                     objects_mask: torch.Tensor) -> dict[str, torch.Tensor]:
    """Sums over agent slots with a recorded future of the min-over-modes ADE and FDE, the most likely
    mode's ADE and FDE (m, at the 8 pose times, valid poses only; FDE at the last valid pose), and
    the count. `forecast_xy` (B, N, K, 8, 2), `agent_boxes` (B, A ≥ N, 8, 4)."""
    n = forecast_xy.shape[1]
    gt = agent_boxes[:, :n]
    valid = (gt[..., 3] > 0.5) & objects_mask[..., None]
    count = valid.sum(-1)
    use = count > 0
    err = (forecast_xy - gt[:, :, None, :, :2]).norm(dim=-1)                      # (B, N, K, 8)
    ade = (err * valid[:, :, None]).sum(-1) / count.clamp(min=1)[..., None]
    last = (valid * torch.arange(1, 9, device=valid.device)).argmax(-1)           # last valid pose index
    fde = err.gather(-1, last[:, :, None, None].expand(*err.shape[:3], 1)).squeeze(-1)
    top = probs.argmax(-1, keepdim=True)
    return {"min_ade_sum": ade.amin(-1)[use].sum(), "min_fde_sum": fde.amin(-1)[use].sum(),
            "top_ade_sum": ade.gather(-1, top).squeeze(-1)[use].sum(),
            "top_fde_sum": fde.gather(-1, top).squeeze(-1)[use].sum(), "count": use.sum()}
