"""TEST ORACLE, not used in scoring: the NC and TTC collision checks written plainly with shapely.

Every ego and agent box is a shapely polygon and every same-time pair is intersected, without
broadphase, early exits or FCL. It shares the classification rules (`classify`, penalties) and
the TTC counting mask with the FCL checker, so any disagreement between the two is a geometry
disagreement. Tests and `benchmarks/bench_scorer.py` compare both on real scenes.
"""

from __future__ import annotations

import numpy as np
import shapely

from hybridplan.scoring.collision import (CollisionInputs, CollisionResult, first_counted_ttc_hits,
                                          nc_from_first_collisions, ttc_counts, ttc_deltas, ttc_projections)
from hybridplan.scoring.config import CollisionConfig, TTCConfig
from hybridplan.geometry import box_corners


class ShapelyCollisionChecker:
    def __init__(self, collision: CollisionConfig, ttc: TTCConfig, dt_s: float = 0.1):
        self.cfg = collision
        self.ttc_cfg = ttc
        self.dt = dt_s

    def check(self, inp: CollisionInputs) -> CollisionResult:
        ag = inp.agents
        k_n, t_n = inp.ego_xyh.shape[:2]
        n = len(ag)
        first = np.full((k_n, n), -1, dtype=np.int64)
        ttc = np.ones(k_n)
        ttc_step = np.full(k_n, -1, dtype=np.int64)
        ignored = np.zeros(n, dtype=bool)
        if n:
            ego = shapely.polygons(box_corners(inp.ego_xyh[..., :2], inp.ego_xyh[..., 2], inp.ego_length_m,
                                               inp.ego_width_m))                          # (K, T)
            agents = shapely.polygons(box_corners(ag.xy_m, ag.heading_rad, ag.length_m[:, None],
                                                  ag.width_m[:, None]))                   # (N, T)
            if self.cfg.ignore_agents_overlapping_at_t0:
                ignored = shapely.intersects(ego[0, 0], agents[:, 0]) & ag.valid[:, 0]
            hit = shapely.intersects(ego[:, :, None], agents.T[None]) & ag.valid.T[None] & ~ignored  # (K, T, N)
            any_hit = hit.any(axis=1)
            first = np.where(any_hit, np.argmax(hit, axis=1), -1)

            proj = ttc_projections(inp, self.ttc_cfg, self.dt)
            steps = np.arange(proj.shape[1])[:, None] + ttc_deltas(self.ttc_cfg, self.dt)[None]
            ego_proj = shapely.polygons(box_corners(proj[..., :2], proj[..., 2], inp.ego_length_m, inp.ego_width_m))
            agent_at = np.moveaxis(agents[:, steps], 0, 2)[None]                         # (1, S, D, N)
            moving = (inp.ego_speed_mps[:, :proj.shape[1]] >= self.ttc_cfg.min_speed_mps)[..., None, None]
            ttc_hit = shapely.intersects(ego_proj[..., None], agent_at) & ~ignored & moving
            ttc_hit &= ag.valid.T[steps][None]                                            # (K, S, D, N)
            kk, ss, dd, aa = np.nonzero(ttc_hit)                                          # ordered k, s, d, a
            counted = ttc_counts(inp, kk, ss, aa, steps[ss, dd], self.ttc_cfg, self.cfg.behind_angle_deg)
            ttc, ttc_step = first_counted_ttc_hits(kk, ss, aa, counted, lambda i: True, k_n)
        nc, kind, fault = nc_from_first_collisions(inp, first, self.cfg)
        return CollisionResult(nc, first, kind, fault, ttc, ttc_step, ignored, 0)
