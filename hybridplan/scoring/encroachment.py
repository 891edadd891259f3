"""Post-encroachment time against crossing agents: how soon the ego reaches where an agent was.

Rank mode only (a project rule, not an EPDMS metric). NC in rank mode asks whether a plan meets an
agent's forecast at the same time; inside intersections the forecast's timing is what is most
wrong (val: crossing agents 3–11 m off at the collision, docs/RESULTS.md), so a plan that passes a
point a crossing agent occupied a moment earlier collides in evaluation far more often (19 % of
candidates with a gap under 0.5 s, 3 % without one). The gap of a plan is

    PET = min over agents, conflict pairs (i, j) of (t_i − t_j),   t_i ≥ t_j,

over pairs where the ego at step i overlaps the agent's box at step j and their headings differ by
more than `min_angle_rad` (a crossing or merging path, not a car in the same lane: following
distance is TTC's). Bodies are covered by three discs of the box width along their length (centres
at the box centre and (length − width) / 2 either side). Only road users moving at t0 count (a
standing one is NC's). The ego passing first (t_i < t_j) is not counted: it is the agent that would
run into the ego. A compiled loop (numba) visits the latest agent step first and stops once no pair
can beat a plan's gap so far.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hybridplan.scoring.agents import AgentTracks
from hybridplan.scoring.config import CrossingConfig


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
    return _gaps_kernel(np.ascontiguousarray(ego_xy_m, dtype=np.float64),
                        np.ascontiguousarray(ego_heading_rad, dtype=np.float64), float(ego_length_m), float(ego_width_m),
                        np.ascontiguousarray(agents.xy_m, dtype=np.float64),
                        np.ascontiguousarray(agents.heading_rad, dtype=np.float64),
                        np.asarray(agents.length_m, dtype=np.float64), np.asarray(agents.width_m, dtype=np.float64),
                        np.ascontiguousarray(agents.valid), rows.astype(np.int64), float(cfg.min_angle_rad), float(dt_s))


@njit(cache=True)
def _gaps_kernel(ego_xy, ego_h, ego_length, ego_width, a_xy, a_h, a_length, a_width, a_valid, rows, min_angle, dt):
    """The loop of `crossing_gaps_s` over (agent, plan, ego step i, agent step j <= i), latest j first, so
    the first touching pair of a state is its smallest gap; pairs that cannot beat a plan's gap are skipped."""
    k_n, t_n = ego_h.shape
    gaps = np.full(k_n, np.inf)
    e_off = max(ego_length - ego_width, 0.0) / 2.0
    e_r = np.hypot(ego_length, ego_width) / 2.0
    for a in rows:
        lo_x, lo_y, hi_x, hi_y = np.inf, np.inf, -np.inf, -np.inf
        for j in range(t_n):
            if a_valid[a, j]:
                lo_x, hi_x = min(lo_x, a_xy[a, j, 0]), max(hi_x, a_xy[a, j, 0])
                lo_y, hi_y = min(lo_y, a_xy[a, j, 1]), max(hi_y, a_xy[a, j, 1])
        reach = e_r + np.hypot(a_length[a], a_width[a]) / 2.0
        touch = (ego_width + a_width[a]) / 2.0
        a_off = max(a_length[a] - a_width[a], 0.0) / 2.0
        for k in range(k_n):
            for i in range(1, t_n):
                ex, ey = ego_xy[k, i, 0], ego_xy[k, i, 1]
                if ex < lo_x - reach or ex > hi_x + reach or ey < lo_y - reach or ey > hi_y + reach:
                    continue
                ech, esh = np.cos(ego_h[k, i]), np.sin(ego_h[k, i])
                for j in range(i, -1, -1):
                    if (i - j) * dt >= gaps[k]:
                        break
                    if not a_valid[a, j]:
                        continue
                    dx, dy = ex - a_xy[a, j, 0], ey - a_xy[a, j, 1]
                    if dx * dx + dy * dy >= reach * reach:
                        continue
                    angle = abs((ego_h[k, i] - a_h[a, j] + np.pi) % (2.0 * np.pi) - np.pi)
                    if angle <= min_angle:
                        continue
                    ach, ash = np.cos(a_h[a, j]), np.sin(a_h[a, j])
                    hit = False
                    for u in (-1.0, 0.0, 1.0):
                        for w in (-1.0, 0.0, 1.0):
                            px = dx + u * e_off * ech - w * a_off * ach
                            py = dy + u * e_off * esh - w * a_off * ash
                            if px * px + py * py < touch * touch:
                                hit = True
                    if hit:
                        gaps[k] = (i - j) * dt
                        break
    return gaps
