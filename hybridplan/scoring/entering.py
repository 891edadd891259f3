"""Road users that may enter the map during the horizon: one hypothetical car on each entry lane.

Rank mode only (a project rule, not an EPDMS metric). Where the map is the sensed area (SinD's
recordings: a drone's view of one intersection, 84 m × 54 m), road users appear at the map's entry
lanes at any time (train: median 3.5 m from the start of a lane without predecessors), and a plan
fixed at t0 meets the ones that enter after it: 46 of the 196 colliding SinD train samples hit a
road user first seen 0.6–2.1 s after t0, mostly oncoming or crossing (docs/RESULTS.md). The loader
marks the entry lanes where road users were seen entering before t0 (`MapData.entry_lane_ids`: on
SinD nearly every one, on the CommonRoad files none, whose road users are all present from the
first step). Nothing at t0 says when the next one enters, so each such lane holds one car that
enters at t0 (the earliest any can arrive) and follows the lane at `speed_mps`. A plan that reaches
its path after it (the post-encroachment pairs of `scoring/encroachment.py`: the ego at step i where
the car was at step j ≤ i) crosses where a car entering later would be; the planner ranks such
plans lower (`ranking.entering`, `docs/planner.md`). Entry lanes whose own light or a successor's
is red or yellow at t0 hold no car (it would stop at the stop line). A car whose path reaches the
ego's box at t0 (it entered behind the ego on the ego's own lane) is left out from there on: it cannot
drive through the ego, and the lane-following forecast does not know the ego is there.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hybridplan.lanegraph import lane_start_heading
from hybridplan.scene import STOP_STATES, Agents, AgentType, MapData
from hybridplan.scoring.agents import AgentTracks
from hybridplan.scoring.config import EnteringConfig

ENTERING_ID_BASE = -1_000_000
"""Ids of the hypothetical cars: `ENTERING_ID_BASE - k` for the k-th entry lane (never a track id)."""


def entry_lanes(map_data: MapData, skip_red: bool = True) -> list[int]:
    """Indices in `map_data.lanes` of the lanes where road users were seen entering the map before t0
    (`MapData.entry_lane_ids`), less those whose own light or a successor's is red or yellow at t0
    when `skip_red`."""
    stopped = {tl.lane_id for tl in map_data.traffic_lights if tl.state in STOP_STATES}
    out = []
    for k, lane in enumerate(map_data.lanes):
        if lane.id not in map_data.entry_lane_ids:
            continue
        if skip_red and ({lane.id, *lane.successors} & stopped):
            continue
        out.append(k)
    return out


def entering_agents(map_data: MapData, cfg: EnteringConfig) -> Agents:
    """One car per entry lane at the start of its centerline, heading along the lane
    (`lanegraph.lane_start_heading`) at `cfg.speed_mps`, in the map's (ego) frame; no history."""
    rows = entry_lanes(map_data, cfg.skip_red)
    if not rows:
        return Agents.empty()
    centers = [map_data.lanes[k].center_xy_m for k in rows]
    start = np.array([c[0] for c in centers])
    heading = np.array([lane_start_heading(c) for c in centers])
    n = len(rows)
    return Agents(id=ENTERING_ID_BASE - np.arange(n), type=np.full(n, int(AgentType.CAR)), xy_m=start,
                  heading_rad=heading, length_m=np.full(n, cfg.length_m), width_m=np.full(n, cfg.width_m),
                  velocity_mps=cfg.speed_mps * np.column_stack([np.cos(heading), np.sin(heading)]))


def stopped_at_ego(tracks: AgentTracks, ego_length_m: float, ego_width_m: float) -> AgentTracks:
    """Each entering car's track left invalid from the first step its centre comes within the ego's box at
    t0 (ego frame: centred at the origin, heading along x) grown by the car's half size."""
    half_x = (ego_length_m + tracks.length_m[:, None]) / 2
    half_y = (ego_width_m + tracks.width_m[:, None]) / 2
    inside = (np.abs(tracks.xy_m[..., 0]) <= half_x) & (np.abs(tracks.xy_m[..., 1]) <= half_y) & tracks.valid
    reached = np.cumsum(inside, axis=1) > 0
    return replace(tracks, valid=tracks.valid & ~reached)
