"""PDM-Closed-like reference proposals: IDM along the route centerline × lateral offsets × target speeds.

Longitudinal motion runs in the route's arclength s. An agent (forecast box) leads a proposal
at a step when it is ahead of the ego centre along the route and its box, measured across the
route, overlaps the ego's lateral band on that proposal's offset path. The stop lines of red
lights on the route ahead (`red_light_stops`) and the route's end are stopped obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from hybridplan.scoring.agents import AgentTracks
from hybridplan.scoring.config import ReferenceConfig
from hybridplan.scoring.geometry import RouteGeometry
from hybridplan.scoring.lights import LightAreas
from hybridplan.sim.simulate import N_STATES, STEPS_PER_POSE, SimStart


@dataclass(frozen=True)
class ReferenceProposals:
    """P reference proposals (the EP normaliser's and the `pdm_closed` planner's; not the model's
    `Proposals`): 8 poses each (P, 8, 3), their dense 0.1 s poses (P, 41, 3), and what made them."""

    poses_xyh: np.ndarray
    dense_xyh: np.ndarray
    lateral_offset_m: np.ndarray
    target_speed_mps: np.ndarray


def _path_frames(line: np.ndarray, s: np.ndarray):
    """Points, headings and left normals of polyline `line` at arclengths `s` (any shape)."""
    seg = np.diff(line, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    sc = np.clip(s, 0.0, cum[-1])
    i = np.clip(np.searchsorted(cum, sc, side="right") - 1, 0, len(seg) - 1)
    w = (sc - cum[i]) / np.maximum(seg_len[i], 1e-9)
    p = line[i] + w[..., None] * seg[i]
    # beyond the end, continue straight along the last segment
    p = p + (s - sc)[..., None] * (seg[i] / np.maximum(seg_len[i], 1e-9)[..., None])
    heading = np.arctan2(seg[i, 1], seg[i, 0])
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
    return p, heading, normal


def _agents_along_route(route: RouteGeometry, tracks: AgentTracks, s_range: tuple[float, float]):
    """Arclength, signed lateral offset, half extents along/across the route, and speed along it, (N, T)."""
    line = route.centerline_xy_m
    s = route.project(tracks.xy_m)
    p, h, normal = _path_frames(line, s)
    d = np.sum((tracks.xy_m - p) * normal, axis=-1)
    phi = tracks.heading_rad - h
    c, sn = np.abs(np.cos(phi)), np.abs(np.sin(phi))
    hl, hw = tracks.length_m[:, None] / 2, tracks.width_m[:, None] / 2
    along = hl * c + hw * sn
    across = hl * sn + hw * c
    v_along = tracks.speed_mps * np.cos(phi)
    ok = tracks.valid & (s > s_range[0]) & (s < s_range[1])
    return s, d, along, across, v_along, ok


def red_light_stops(areas: LightAreas, known_red: np.ndarray, front_s_m: float) -> list[float]:
    """Arclengths along the route of the stop lines that PDM-Closed stops at: lanes of the route
    governed by a light that is red as the planner knows it at t0 (`lights.red_known_at_t0`: red,
    or yellow with room to stop), whose line is still ahead of the ego's front."""
    sel = areas.on_route & known_red & (areas.stop_s_m > front_s_m)
    return sorted(float(s) for s in areas.stop_s_m[sel])


def build_proposals(route: RouteGeometry, start: SimStart, ego_length_m: float, ego_width_m: float,
                    speed_limit_mps: float, tracks: AgentTracks, stops_s: list[float], cfg: ReferenceConfig,
                    dt_s: float = 0.1) -> ReferenceProposals:
    """IDM proposals along `route` from `start` (forecast `tracks` as lead agents)."""
    offsets = np.repeat(np.asarray(cfg.lateral_offsets_m, dtype=np.float64), len(cfg.speed_fractions))
    targets = np.tile(np.asarray(cfg.speed_fractions, dtype=np.float64) * speed_limit_mps, len(cfg.lateral_offsets_m))
    n_p = len(offsets)
    s0 = float(route.project(np.asarray(start.xy_m)[None])[0])
    idm = cfg.idm
    half_l, half_w = ego_length_m / 2, ego_width_m / 2
    if len(tracks):
        a_s, a_d, a_along, a_across, a_v, a_ok = _agents_along_route(route, tracks, (s0 - 50.0, np.inf))
    stop_s = np.array(list(stops_s) + [route.length_m], dtype=np.float64)
    stop_s = stop_s[stop_s > s0 + 0.5]
    sqrt_ab = 2.0 * np.sqrt(idm.accel_max_mps2 * idm.decel_mps2)
    # What does not depend on the proposals' own motion is computed for all steps at once:
    # which agent may lead which proposal (valid, beyond s0 - 50 m, its box across the route
    # overlapping the proposal's band) and the arclength of its rear minus the ego's half length.
    # Agents that never may lead are dropped. Per step only "ahead of s" and the nearest remain.
    may_t = np.zeros((N_STATES, n_p, 0), dtype=np.bool_)
    a_s_t = rear_t = v_t = np.zeros((N_STATES, 0))
    if len(tracks):
        blocks = np.abs(a_d[None] - offsets[:, None, None]) < (half_w + a_across[None] + cfg.lead_lateral_margin_m)
        may = blocks & a_ok[None]                                                  # (P, N, T)
        rows = np.flatnonzero(may.any(axis=(0, 2)))
        if len(rows):
            may_t = np.ascontiguousarray(may[:, rows].transpose(2, 0, 1))            # (T, P, N')
            a_s_t = np.ascontiguousarray(a_s[rows].T)                                # (T, N')
            rear_t = np.ascontiguousarray((a_s[rows] - a_along[rows] - half_l).T)    # (T, N')
            v_t = np.ascontiguousarray(a_v[rows].T)                                  # (T, N')
    stop_gap = float(np.min(stop_s)) - half_l if len(stop_s) else np.inf
    idm_consts = np.array([idm.min_gap_m, idm.headway_s, idm.accel_max_mps2, idm.decel_mps2, idm.exponent, sqrt_ab,
                           dt_s, stop_gap])
    s_hist = _idm_unroll(s0, max(start.speed_mps, 0.0), targets, may_t, a_s_t, rear_t, v_t, idm_consts, N_STATES)
    p, h, normal = _path_frames(route.centerline_xy_m, s_hist)
    xy = p + offsets[:, None, None] * normal
    dense = np.concatenate([xy, h[..., None]], axis=-1)
    poses = dense[:, STEPS_PER_POSE::STEPS_PER_POSE]
    return ReferenceProposals(poses, dense, offsets, targets)


@njit(cache=True)
def _idm_unroll(s0, v0, targets, may_t, a_s_t, rear_t, v_t, consts, n_states):
    """Arclengths (P, n_states) of P IDM followers at 0.1 s steps.

    At each step a proposal's leader is the nearest agent that may lead it and is ahead of it
    (gap: the agent's rear minus the ego's half length minus s), or the stop (`consts[7]`, inf for
    none) where nearer; an agent at an infinite gap is no leader.
    """
    min_gap, headway, a_max, decel, exponent, sqrt_ab, dt, stop_gap = consts
    n_p = targets.shape[0]
    n_a = a_s_t.shape[1]
    out = np.empty((n_p, n_states))
    for p in range(n_p):
        s, v = s0, v0
        for t in range(n_states):
            out[p, t] = s
            if t + 1 == n_states:
                break
            gap, v_lead = np.inf, 0.0
            for j in range(n_a):
                if may_t[t, p, j] and a_s_t[t, j] > s:
                    g = rear_t[t, j] - s
                    if g < gap:
                        gap, v_lead = g, v_t[t, j]
            g_stop = stop_gap - s
            if g_stop < gap:
                gap, v_lead = g_stop, 0.0
            free = 1.0 - (v / targets[p]) ** exponent
            s_star = min_gap + max(0.0, v * headway + v * (v - v_lead) / sqrt_ab)
            inter = (s_star / max(gap, 1e-2)) ** 2 if np.isfinite(gap) else 0.0
            accel = min(max(a_max * (free - inter), -decel), a_max)
            v = max(0.0, v + accel * dt)
            s = s + v * dt
    return out
