"""Robust rank-mode safety: the agent rows NC and TTC judge a candidate against (`robust` in the config).

Where the forecast is uncertain a candidate is judged against more than one future per agent:
- the forecast's modes: every row at least `min_probability` likely, and each agent's most likely row;
- a braking lead (`brake_lead`): a moving vehicle ahead on the ego's route (by default only one
  whose path enters a junction or runs into something standing: a queue), its most likely path
  re-timed to decelerate at `decel_mps2` to a stop (never faster than that path);
- an accelerating crosser (`accelerating`): a vehicle crossing or oncoming the route, not seen braking
  hard, forecast along its lanes keeping an acceleration (its observed one, clipped to a band): the
  rule forecast keeps only braking, and for such a vehicle the faster future reaches the conflict first.
- a standing follower (`follower`): a vehicle standing right behind a standing ego in its lane,
  moving off soon after t0 without regard for the ego (it stood when first seen, so an ego creeping
  ahead of it is at fault when it arrives; an ego standing still or moving off is not).

Rule: a candidate's NC and TTC are the **worst over the kept hypotheses**, each agent's futures
taken independently. NC and TTC are gates of a safety check: a plan that rear-ends the lead in a
future the forecast itself calls plausible is not safe, whatever the other futures do, and the
model's mode probabilities are not calibrated well enough to trade a collision against its
likelihood (an expectation would let a plan that collides in a 30 % future beat one that brakes).
The threshold decides what is plausible. The worst case over every combination of the agents'
futures is exactly the checker run over all kept rows as if they were agents (NC is a minimum
over agents, TTC an "any" over agents, and NAVSIM's per-agent rules, ignoring an agent after its
first collision or after an uncounted TTC hit, apply per row, i.e. per hypothesis), so nothing
is enumerated. Eval mode never comes here (recorded futures).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from hybridplan.scene import Agents, AgentType, wrap_angle
from hybridplan.scoring.agents import AgentTracks
from hybridplan.scoring.config import AcceleratingConfig, BrakeLeadConfig, FollowerConfig, RobustConfig
from hybridplan.scoring.forecast import along_track, observed_accel_mps2
from hybridplan.scoring.geometry import MapGeometry, RouteGeometry

VEHICLES = np.array([int(t) for t in (AgentType.CAR, AgentType.TRUCK, AgentType.BUS, AgentType.MOTORCYCLE,
                                      AgentType.BICYCLE)])
"""Road users that can lead the ego in its lane and brake (pedestrians and static objects do not)."""
QUEUE_GAP_M = 2.0
"""A lead whose path comes this close (between box ends) to an object standing ahead of it is queueing."""
QUEUE_LATERAL_M = 0.5
"""... where the object's box overlaps the lead's lane band widened by this on either side."""


def judged_tracks(tracks: AgentTracks, geom: MapGeometry, route: RouteGeometry, ego_s_m: float, reach_m: float,
                  cfg: RobustConfig, dt_s: float) -> AgentTracks:
    """The rows NC and TTC are judged against: `tracks` itself where nothing is added or dropped."""
    if not cfg.enabled:
        return tracks.most_likely()
    keep = tracks.most_likely_rows | (tracks.probability >= cfg.min_probability)
    kept = tracks if keep.all() else tracks.subset(keep)
    if not cfg.brake_lead.enabled:
        return kept
    leads = braking_leads(tracks.most_likely(), geom, route, ego_s_m, reach_m, cfg.brake_lead, dt_s)
    return kept.concat(leads) if len(leads) else kept


def braking_leads(likely: AgentTracks, geom: MapGeometry, route: RouteGeometry, ego_s_m: float, reach_m: float,
                  cfg: BrakeLeadConfig, dt_s: float) -> AgentTracks:
    """Braking-lead rows (probability 0: a constructed worst case, not a forecast mode) of the vehicles
    of `likely` (one row per agent) that are faster than `min_speed_mps` at t0, ahead of the ego centre
    along the route by at most `reach_m`, within `max_lateral_offset_m` of its centerline and heading
    within `max_heading_diff_rad` of its direction; with `trigger: junction_or_queue`, only those whose
    path enters an intersection lane (`entering_junction`) or runs into an object standing ahead
    (`queueing`)."""
    rows = np.flatnonzero(np.isin(likely.type, VEHICLES) & likely.valid[:, 0]
                          & (likely.speed_mps[:, 0] > cfg.min_speed_mps))
    if len(rows):
        s, d, tangent = route.locate(likely.xy_m[rows, 0])
        along = np.abs(wrap_angle(likely.heading_rad[rows, 0] - tangent)) <= cfg.max_heading_diff_rad
        rows = rows[along & (s > ego_s_m) & (s - ego_s_m <= reach_m) & (d <= cfg.max_lateral_offset_m)]
    if len(rows) and cfg.trigger == "junction_or_queue":
        rows = rows[entering_junction(likely, rows, geom) | queueing(likely, rows, cfg.min_speed_mps)]
    lead = likely.subset(rows)
    if not len(rows):
        return lead
    n_steps = lead.xy_m.shape[1]
    time = np.arange(n_steps) * dt_s
    v0 = lead.speed_mps[:, 0]
    path_s = np.concatenate([np.zeros((len(lead), 1)),
                             np.cumsum(np.linalg.norm(np.diff(lead.xy_m, axis=1), axis=-1), axis=1)], axis=1)
    braking, _ = along_track(v0, np.full(len(v0), -cfg.decel_mps2), np.inf, time)
    s_brake = np.minimum(braking, path_s)
    xy = np.empty_like(lead.xy_m)
    heading = np.empty_like(lead.heading_rad)
    for r in range(len(lead)):
        unwrapped = np.unwrap(lead.heading_rad[r])
        xy[r, :, 0] = np.interp(s_brake[r], path_s[r], lead.xy_m[r, :, 0])
        xy[r, :, 1] = np.interp(s_brake[r], path_s[r], lead.xy_m[r, :, 1])
        heading[r] = wrap_angle(np.interp(s_brake[r], path_s[r], unwrapped))
    speed = np.concatenate([v0[:, None], np.diff(s_brake, axis=1) / dt_s], axis=1)
    return AgentTracks(lead.type, lead.length_m, lead.width_m, xy, heading, speed, lead.valid, lead.agent_index,
                       np.zeros(len(lead)))


def accelerating_rows(agents: Agents, route: RouteGeometry, reach_m: float, cfg: AcceleratingConfig,
                      forecast: Callable[[Agents], AgentTracks]) -> AgentTracks | None:
    """The accelerating-crosser rows (probability 0, named by `agent_index`) of the `accelerating_crossers`
    among `agents`, from `forecast` (the lane-following rule keeping their acceleration); None if none."""
    rows = accelerating_crossers(agents, route, reach_m, cfg)
    if not len(rows):
        return None
    mask = np.zeros(len(agents), dtype=bool)
    mask[rows] = True
    return replace(forecast(agents.subset(mask)), agent_index=rows, probability=np.zeros(len(rows)))


def accelerating_crossers(agents: Agents, route: RouteGeometry, reach_m: float, cfg: AcceleratingConfig
                          ) -> np.ndarray:
    """Rows of `agents` that get the accelerating-crosser hypothesis: vehicles whose observed acceleration
    at t0 is at least `min_observed_mps2` (not braking harder), within `reach_m` of the ego, heading at
    least `min_heading_diff_rad` away from the route's direction at their projection (oncoming or crossing)."""
    if not len(agents):
        return np.zeros(0, dtype=np.int64)
    xy = np.asarray(agents.xy_m, dtype=np.float64).reshape(-1, 2)
    rows = np.flatnonzero(np.isin(agents.type, VEHICLES) & (observed_accel_mps2(agents) >= cfg.min_observed_mps2)
                          & (np.linalg.norm(xy, axis=1) <= reach_m))
    if len(rows):
        _, _, tangent = route.locate(xy[rows])
        rows = rows[np.abs(wrap_angle(np.asarray(agents.heading_rad)[rows] - tangent)) >= cfg.min_heading_diff_rad]
    return rows


def standing_followers(agents: Agents, ego_speed_mps: float, cfg: FollowerConfig) -> np.ndarray:
    """Rows of `agents` (ego frame: the ego's centre at the origin, heading along x) that get the
    standing-follower hypothesis where the ego stands (at most `max_ego_speed_mps`): vehicles at most
    `max_speed_mps` fast, their centre behind the ego's by at most `max_behind_m`, within
    `max_lateral_m` of its line and `max_heading_diff_rad` of its heading."""
    if not len(agents) or ego_speed_mps > cfg.max_ego_speed_mps:
        return np.zeros(0, dtype=np.int64)
    xy = np.asarray(agents.xy_m, dtype=np.float64).reshape(-1, 2)
    speed = np.linalg.norm(np.asarray(agents.velocity_mps, dtype=np.float64).reshape(-1, 2), axis=1)
    heading = np.abs(wrap_angle(np.asarray(agents.heading_rad, dtype=np.float64).reshape(-1)))
    return np.flatnonzero(np.isin(agents.type, VEHICLES) & (speed <= cfg.max_speed_mps) & (xy[:, 0] < 0.0)
                          & (xy[:, 0] >= -cfg.max_behind_m) & (np.abs(xy[:, 1]) <= cfg.max_lateral_m)
                          & (heading <= cfg.max_heading_diff_rad))


def follower_rows(agents: Agents, ego_speed_mps: float, cfg: FollowerConfig, n_steps: int, dt_s: float
                  ) -> AgentTracks | None:
    """The standing-follower rows (probability 0, named by `agent_index`) of the `standing_followers`:
    each stands until `start_s`, then moves off from its t0 box at `accel_mps2`, straight along its heading;
    None if none."""
    rows = standing_followers(agents, ego_speed_mps, cfg)
    if not len(rows):
        return None
    t = np.maximum(np.arange(n_steps) * dt_s - cfg.start_s, 0.0)                        # time moving
    heading = np.asarray(agents.heading_rad, dtype=np.float64)[rows]
    travel = 0.5 * cfg.accel_mps2 * t ** 2                                              # (T,)
    direction = np.column_stack([np.cos(heading), np.sin(heading)])                     # (R, 2)
    xy = np.asarray(agents.xy_m, dtype=np.float64)[rows][:, None] + travel[None, :, None] * direction[:, None]
    speed = np.broadcast_to(cfg.accel_mps2 * t, (len(rows), n_steps)).copy()
    speed[:, 0] = np.linalg.norm(np.asarray(agents.velocity_mps, dtype=np.float64)[rows], axis=1)
    return AgentTracks(np.asarray(agents.type)[rows], np.asarray(agents.length_m, dtype=np.float64)[rows],
                       np.asarray(agents.width_m, dtype=np.float64)[rows], xy,
                       np.repeat(heading[:, None], n_steps, axis=1), speed, np.ones((len(rows), n_steps), dtype=bool),
                       rows, np.zeros(len(rows)))


def entering_junction(likely: AgentTracks, rows: np.ndarray, geom: MapGeometry) -> np.ndarray:
    """(R,) whether the path of each row enters an intersection lane after t0 (its centre in one at a
    later step, not at t0)."""
    if not geom.intersection_mask.any():
        return np.zeros(len(rows), dtype=bool)
    n_steps = likely.xy_m.shape[1]
    near, member = geom.membership_near(likely.xy_m[rows])
    inside = (member & geom.intersection_mask[near]).any(-1).reshape(len(rows), n_steps) & likely.valid[rows]
    return ~inside[:, 0] & inside[:, 1:].any(axis=1)


def queueing(likely: AgentTracks, rows: np.ndarray, standing_mps: float) -> np.ndarray:
    """(R,) whether the path of each row runs into an object standing ahead of it (at most
    `standing_mps` at t0: the end of a queue, a stopped car, a static object): at some step the
    object's centre is ahead of the row's along its heading by less than their half lengths plus
    `QUEUE_GAP_M`, and beside its line by less than their half widths plus `QUEUE_LATERAL_M`."""
    out = np.zeros(len(rows), dtype=bool)
    standing = np.flatnonzero(likely.initial_speed_mps <= standing_mps)
    for i, r in enumerate(rows):
        others = standing[standing != r]
        if not len(others):
            continue
        d = likely.xy_m[others] - likely.xy_m[r][None]                                  # (Q, T, 2)
        c, s = np.cos(likely.heading_rad[r]), np.sin(likely.heading_rad[r])
        lon, lat = d[..., 0] * c + d[..., 1] * s, d[..., 1] * c - d[..., 0] * s
        reach = (likely.length_m[r] + likely.length_m[others])[:, None] / 2 + QUEUE_GAP_M
        side = (likely.width_m[r] + likely.width_m[others])[:, None] / 2 + QUEUE_LATERAL_M
        hit = (lon > 0) & (lon < reach) & (np.abs(lat) < side) & likely.valid[others] & likely.valid[r][None]
        out[i] = bool(hit.any())
    return out
