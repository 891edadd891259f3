"""Post-encroachment time against crossing agents: how soon the ego reaches where an agent was.

Rank mode only (a project rule, not an EPDMS metric). NC in rank mode asks whether a plan meets an
agent's forecast at the same time; inside intersections the forecast's timing is what is most
wrong (val: crossing agents 3–11 m off at the collision, docs/RESULTS.md), so a plan that passes a
point a crossing agent occupied a moment earlier collides in evaluation far more often (19 % of
candidates with a gap under 0.5 s, 3 % without one). The gap of a plan is

    PET = min over agents, conflict pairs (i, j) of (t_i − t_j),   t_i ≥ t_j,

over pairs where the ego at step i overlaps the agent's box at step j and their headings differ by
more than `min_angle_rad` (a crossing or merging path, not a car in the same lane: following
distance is TTC's). Bodies are covered by three discs of the box width along their length. Only
road users moving at t0 count (a standing one is NC's). The ego passing first (t_i < t_j) is not
counted: it is the agent that would run into the ego.
"""

from __future__ import annotations

import numpy as np

from hybridplan.scene import wrap_angle
from hybridplan.scoring.agents import AgentTracks
from hybridplan.scoring.config import CrossingConfig

DISC_OFFSETS = np.array([-1.0, 0.0, 1.0])
"""Disc centres along the body, in units of (length − width) / 2."""


def _discs(xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """(…, 3, 2) centres of three discs of radius width / 2 that cover a box of `length` × `width`."""
    off = np.maximum(length - width, 0.0)[..., None] / 2.0 * DISC_OFFSETS
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    return xy[..., None, :] + off[..., None] * direction[..., None, :]


def crossing_gaps_s(ego_xy_m: np.ndarray, ego_heading_rad: np.ndarray, ego_length_m: float, ego_width_m: float,
                    agents: AgentTracks, cfg: CrossingConfig, dt_s: float, ignored: np.ndarray | None = None
                    ) -> np.ndarray:
    """(K,) each plan's post-encroachment time in s against crossing agents (inf without a conflict).

    `ego_xy_m` (K, T, 2) and `ego_heading_rad` (K, T): simulated box-centre states from t0 at `dt_s`;
    `agents` (N, T): the rank-mode forecasts; `ignored` (N,): rows left out (overlapping the ego at t0).
    Ego step 0 is not a conflict (it is where the ego stands).
    """
    k, t = ego_heading_rad.shape
    gaps = np.full(k, np.inf)
    if not len(agents) or t < 2:
        return gaps
    moving = ~agents.is_static & (agents.initial_speed_mps > cfg.min_agent_speed_mps) & agents.valid[:, 0]
    if ignored is not None:
        moving &= ~ignored
    rows = np.flatnonzero(moving)
    if not len(rows):
        return gaps
    ego_c = ego_xy_m[:, 1:]                                                           # (K, T-1, 2)
    ego_h = ego_heading_rad[:, 1:]
    ego_d = _discs(ego_c, ego_h, np.full(ego_h.shape, ego_length_m), np.full(ego_h.shape, ego_width_m))
    lo, hi = ego_c.reshape(-1, 2).min(axis=0), ego_c.reshape(-1, 2).max(axis=0)
    ego_r = np.hypot(ego_length_m, ego_width_m) / 2.0
    steps = np.arange(t)
    for a in rows:
        v = agents.valid[a]
        axy = agents.xy_m[a][v]
        reach = ego_r + np.hypot(agents.length_m[a], agents.width_m[a]) / 2.0
        if np.any(axy.min(axis=0) > hi + reach) or np.any(axy.max(axis=0) < lo - reach):
            continue
        # bounding circles first, then the three discs of each body for the pairs that remain
        d2 = np.sum((ego_c[:, :, None, :] - axy[None, None]) ** 2, axis=-1)          # (K, T-1, valid steps)
        kk, ii, jj = np.nonzero(d2 < reach * reach)
        if not len(kk):
            continue
        a_step = steps[v][jj]
        e_step = ii + 1
        later = e_step >= a_step
        kk, ii, e_step, a_step = kk[later], ii[later], e_step[later], a_step[later]
        angle = np.abs(wrap_angle(ego_h[kk, ii] - agents.heading_rad[a, a_step]))
        cross = angle > cfg.min_angle_rad
        kk, ii, e_step, a_step = kk[cross], ii[cross], e_step[cross], a_step[cross]
        if not len(kk):
            continue
        other = _discs(agents.xy_m[a, a_step], agents.heading_rad[a, a_step], np.full(len(a_step), agents.length_m[a]),
                       np.full(len(a_step), agents.width_m[a]))                      # (P, 3, 2)
        gap = np.linalg.norm(ego_d[kk, ii][:, :, None, :] - other[:, None], axis=-1).min(axis=(1, 2))
        touch = gap < (ego_width_m + agents.width_m[a]) / 2.0
        np.minimum.at(gaps, kk[touch], (e_step[touch] - a_step[touch]) * dt_s)
    return gaps
