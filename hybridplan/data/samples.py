"""`ScenarioRecord` → `Scene` samples: the sample grid, and one scene per (ego, t0) in its ego frame.

Every recorded car, truck or bus with enough trajectory is an ego at each t0 on a grid of
`stride_s`; egos that stay parked for the whole window are dropped where the config says so. The
other obstacles present at t0 within `agent_radius_m` are its agents (with their observed past);
every other obstacle recorded in the 4 s horizon goes to the ground truth (`other_agents`), as do
the light states over the horizon. Anything dropped is counted by reason; nothing silently.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import shapely

from hybridplan.data.config import DataConfig
from hybridplan.data.record import DataError, LoadReport, SampleSpec, ScenarioRecord, Track
from hybridplan.lanegraph import (build_route, command_from_route, lane_start_heading, through_intersections,
                                  trace_lanes)
from hybridplan.scene import (AGENT_FUTURE_STEPS, DT_S, HISTORY_TIMES_S, AgentFutures, Agents, AgentType, EgoState,
                              Frame, GroundTruth, Lane, LightState, MapData, Route, Scene, SceneValidationError,
                              STOP_STATES, TrafficLight, wrap_angle)

HISTORY_STEPS = 15
"""t0 - 1.5 s."""
FUTURE_STEPS = 40
"""t0 + 4.0 s."""
PREVIOUS_STEPS = 5
"""The sample 0.5 s earlier (for EC)."""
_HISTORY_OFFSETS = np.round(HISTORY_TIMES_S / DT_S).astype(np.int64)
_ENTRY_HEADING_RAD = 0.8
"""A road user entering on a lane heads along it (`lanegraph.lane_start_heading`) within this."""


def sample_grid(record: ScenarioRecord, config: DataConfig) -> tuple[list[SampleSpec], Counter]:
    """Ego candidates × t0 steps on the stride grid, and the samples left out by reason."""
    stride = max(1, int(round(config.stride_s / DT_S)))
    lead = HISTORY_STEPS + (PREVIOUS_STEPS if config.require_previous else 0)
    min_travel_m = config.min_ego_travel_m.get(config.family_of(record.map_name), 0.0)
    specs, skipped = [], Counter()
    for track in record.tracks.values():
        if track.type_name not in config.ego_types:
            continue
        for t0 in range(track.first_step + lead, track.last_step - FUTURE_STEPS + 1, stride):
            if min_travel_m > 0 and ego_travel_m(track, t0) < min_travel_m:
                skipped["ego_parked"] += 1
                continue
            specs.append(SampleSpec(track.id, t0))
    return specs, skipped


def ego_travel_m(track: Track, t0_step: int) -> float:
    """How far the ego gets from where it was at t0 - 1.5 s, over t0 - 1.5 s .. t0 + 4 s."""
    xy = track.states[t0_step - HISTORY_STEPS - track.first_step: t0_step + FUTURE_STEPS + 1 - track.first_step, :2]
    return float(np.sqrt(np.max(np.sum((xy - xy[0]) ** 2, axis=1))))


def ego_window_ok(record: ScenarioRecord, ego_id: int, t0_step: int) -> bool:
    track = record.tracks.get(ego_id)
    return track is not None and track.covers(t0_step - HISTORY_STEPS, t0_step + FUTURE_STEPS)


def build_scene(record: ScenarioRecord, ego_id: int, t0_step: int, config: DataConfig | None = None) -> Scene:
    """The sample of ego `ego_id` at `t0_step`, in its ego frame. Raises `DataError` if impossible."""
    config = config or DataConfig()
    tag = f"{record.path}: ego {ego_id} at step {t0_step}"
    if not ego_window_ok(record, ego_id, t0_step):
        raise DataError(f"{tag}: ego not recorded from t0-1.5 s to t0+4 s")
    try:
        return _build_scene(record, ego_id, t0_step, config, tag)
    except SceneValidationError as exc:
        raise DataError(f"{tag}: invalid scene ({exc})") from None


def _build_scene(record: ScenarioRecord, ego_id: int, t0_step: int, config: DataConfig, tag: str) -> Scene:
    ego = record.tracks[ego_id]
    x0, y0, h0 = ego.at(t0_step)[:3]
    frame = Frame(np.array([x0, y0]), float(h0))

    hist = ego.states[t0_step + _HISTORY_OFFSETS - ego.first_step]
    ego_state = EgoState(frame.to_ego(hist[:, :2]), frame.heading_to_ego(hist[:, 2]), hist[:, 3], hist[:, 4],
                         ego.length_m, ego.width_m)

    fut_steps = t0_step + np.arange(5, FUTURE_STEPS + 1, 5)
    fut = ego.states[fut_steps - ego.first_step]
    ego_future = np.column_stack([frame.to_ego(fut[:, :2]), frame.heading_to_ego(fut[:, 2])])

    (agents, futures), (others, other_futures) = _agents(record, ego_id, t0_step, frame, config)
    lanes = _lanes_near(record, frame, config.map_radius_m)
    if not lanes:
        raise DataError(f"{tag}: no lanelet within {config.map_radius_m} m")

    dense = ego.states[t0_step - ego.first_step: t0_step + FUTURE_STEPS + 1 - ego.first_step]
    trace = trace_lanes(record.lane_index, dense[:, :2], dense[:, 2])
    if not trace.lane_ids:
        raise DataError(f"{tag}: the ego future lies on no lanelet")
    lanes_by_id = record.lane_index.by_id
    if record.intersections_from_file:
        trace = through_intersections(lanes_by_id, trace, dense[:, :2], record.intersection_lane_ids)
    route_src = build_route(lanes_by_id, trace.lane_ids, trace.move_points, frame.origin_xy_m,
                            config.route_min_length_m)
    rule = config.command
    command = command_from_route(route_src.centerline_xy_m, frame.origin_xy_m, frame.heading_rad,
                                 rule.lookahead_m, rule.turn_heading_rad, rule.min_route_ahead_m)
    kept = {lane.id for lane in lanes}
    lights, light_states = _lights(record, t0_step, frame, kept)
    stop_lines = tuple(frame.to_ego(line) for line in record.stop_lines_xy_m
                       if np.hypot(*(line.mean(axis=0) - frame.origin_xy_m)) <= config.map_radius_m)
    map_data = MapData(lanes, traffic_lights=lights, stop_lines_xy_m=stop_lines,
                       intersection_lane_ids=record.intersection_lane_ids & kept,
                       entry_lane_ids=frozenset(i for i, step in _entries(record, config).items()
                                                if step <= t0_step and i in kept))
    route = Route(route_src.lane_ids, frame.to_ego(route_src.centerline_xy_m))
    truth = GroundTruth(ego_future_xyh=ego_future, agent_futures=futures, route=route, other_agents=others,
                        other_futures=other_futures, light_states=light_states)
    return Scene(
        scene_id=f"{record.stem}:{ego_id}:{t0_step}", frame=frame, ego=ego_state, agents=agents, map=map_data,
        command=command, speed_limit_mps=_speed_limit(record, route_src.lane_ids, config), truth=truth,
        source=record.path, ego_track_id=ego_id, t0_step=t0_step)


def previous_scene(record: ScenarioRecord, scene: Scene, config: DataConfig | None = None) -> Scene | None:
    """The same ego's sample 0.5 s before `scene`, or None where the ego is not recorded long enough."""
    t_prev = scene.t0_step - PREVIOUS_STEPS
    if not ego_window_ok(record, scene.ego_track_id, t_prev):
        return None
    return build_scene(record, scene.ego_track_id, t_prev, config)


def record_stem_of(scene: Scene) -> str:
    """The record a loaded scene came from (its id is `<record stem>:<ego id>:<t0 step>`)."""
    return scene.scene_id.rsplit(":", 2)[0]


def red_or_yellow_ahead(scene: Scene) -> bool:
    """The recorded route crosses, ahead of the ego, the stop line of a light that governs a route lane
    and is red or yellow at some step of the horizon (ground truth).

    Crossing the line, not only listing the lane, matters at intersections whose lanelets overlap:
    a route traced through overlapping lanelets may name a lane of another approach.
    """
    truth = scene.require_truth()
    route_ids = set(truth.route.lane_ids)
    states = scene.light_states_at(np.arange(AGENT_FUTURE_STEPS))
    rows = [row for row, light in enumerate(scene.map.traffic_lights)
            if light.lane_id in route_ids and np.isin(states[row], STOP_STATES).any()]
    if not rows:
        return False
    route = shapely.LineString(truth.route.centerline_xy_m)
    s_ego = route.project(shapely.Point(0.0, 0.0))
    for row in rows:
        crossing = shapely.get_parts(route.intersection(shapely.LineString(scene.map.traffic_lights[row].stop_line_xy_m)))
        if any(route.project(p) > s_ego for p in crossing if isinstance(p, shapely.Point)):
            return True
    return False


def _lanes_near(record: ScenarioRecord, frame: Frame, radius_m: float) -> tuple[Lane, ...]:
    """The lanes with a bound vertex within `radius_m` of the ego, in the ego frame."""
    pack = record.derived.get("lane_points")
    if pack is None:
        parts = [a for lane in record.lanes for a in (lane.left_xy_m, lane.right_xy_m, lane.center_xy_m)]
        ends = np.cumsum([len(a) for a in parts])
        pack = (np.concatenate(parts), np.concatenate([[0], ends[:-1]]).reshape(-1, 3), ends.reshape(-1, 3))
        record.derived["lane_points"] = pack
    points, starts, ends = pack
    d2 = np.sum((points - frame.origin_xy_m) ** 2, axis=1)
    bound_d2 = np.minimum.reduceat(d2, starts[:, [0, 2]].ravel())[::2]  # left and right bound of each lane
    ego_points = frame.to_ego(points)
    out = []
    for k in np.flatnonzero(bound_d2 <= radius_m * radius_m):
        lane = record.lanes[k]
        left, right, center = (ego_points[a:b] for a, b in zip(starts[k], ends[k]))
        out.append(Lane(lane.id, left, right, center, lane.successors, lane.predecessors, lane.left_id,
                        lane.left_same_direction, lane.right_id, lane.right_same_direction, lane.speed_limit_mps))
    return tuple(out)


def _entries(record: ScenarioRecord, config: DataConfig) -> dict[int, int]:
    """Lane id → the first step at which a road user entered the map on that lane: a track that starts
    after the record's first step, within `entry_match_m` of the start of a lane without predecessors
    and heading along it (within `_ENTRY_HEADING_RAD` of `lane_start_heading`). Pedestrians are left
    out (they walk beside lanes). Derived once per record and match distance."""
    key = ("entries", config.entry_match_m)
    found = record.derived.get(key)
    if found is not None:
        return found
    entry = [lane for lane in record.lanes if not lane.predecessors]
    found = {}
    if entry:
        start = np.array([lane.center_xy_m[0] for lane in entry])
        direction = np.array([lane_start_heading(lane.center_xy_m) for lane in entry])
        for track in record.tracks.values():
            if track.first_step <= 0 or track.type == AgentType.PEDESTRIAN:
                continue
            x, y, h = track.states[0, :3]
            near = np.hypot(start[:, 0] - x, start[:, 1] - y) <= config.entry_match_m
            along = np.abs(wrap_angle(h - direction)) <= _ENTRY_HEADING_RAD
            for k in np.flatnonzero(near & along):
                lane_id = entry[k].id
                found[lane_id] = min(found.get(lane_id, track.first_step), track.first_step)
    record.derived[key] = found
    return found


def _speed_limit(record: ScenarioRecord, route_ids, config: DataConfig) -> float:
    by_id = record.lane_index.by_id
    limits = [by_id[i].speed_limit_mps for i in route_ids if i in by_id and not np.isnan(by_id[i].speed_limit_mps)]
    if limits:
        return float(limits[0])
    for prefix, value in config.speed_limit_by_map_prefix_mps.items():
        if record.stem.startswith(prefix):
            return float(value)
    return float(config.default_speed_limit_mps)


def _lights(record: ScenarioRecord, t0: int, frame: Frame, kept: set[int]):
    """Rows for the governed lanes kept in the map: the state at t0, and the states over the horizon."""
    governed = [g for g in record.governed_lanes if g.lane_id in kept and g.light_id in record.light_states]
    if not governed:
        return (), np.zeros((0, AGENT_FUTURE_STEPS), dtype=np.int64)
    codes = np.array([record.light_states[g.light_id] for g in governed], dtype=np.int64)
    states = codes[:, np.clip(t0 + np.arange(AGENT_FUTURE_STEPS), 0, codes.shape[1] - 1)]
    lines = frame.to_ego(np.array([g.stop_line_xy_m for g in governed]))
    rows = tuple(TrafficLight(lane_id=g.lane_id, state=LightState(int(states[k, 0])), stop_line_xy_m=lines[k],
                              light_id=g.light_id) for k, g in enumerate(governed))
    return rows, states


def _agents(record: ScenarioRecord, ego_id: int, t0: int, frame: Frame, config: DataConfig):
    """(agents seen at t0 within the radius, their futures), (every other track of the horizon, futures)."""
    seen, other = [], []
    r2 = config.agent_radius_m ** 2
    for track in record.tracks_between(t0, t0 + FUTURE_STEPS):
        if track.id == ego_id:
            continue
        if track.first_step <= t0 <= track.last_step:
            x, y = track.at(t0)[:2]
            if (x - frame.origin_xy_m[0]) ** 2 + (y - frame.origin_xy_m[1]) ** 2 <= r2:
                seen.append(track)
                continue
        other.append(track)
    return _table(seen, t0, frame, with_history=True), _table(other, t0, frame, with_history=False)


def _table(tracks: list[Track], t0: int, frame: Frame, *, with_history: bool) -> tuple[Agents, AgentFutures]:
    """Agents (box at t0, or at their first step of the horizon) and their futures at 0.1 s, ego frame."""
    if not tracks:
        return Agents.empty(), AgentFutures.empty()
    st, ok = map(np.array, zip(*(track.window(t0 + np.arange(AGENT_FUTURE_STEPS)) for track in tracks)))
    xy, hd = frame.to_ego(st[..., :2]), frame.heading_to_ego(st[..., 2])
    vel = (st[..., 3:4] * np.stack([np.cos(st[..., 2]), np.sin(st[..., 2])], axis=-1)) @ frame._rotation
    history = {}
    if with_history:
        past, past_ok = map(np.array, zip(*(track.window(t0 + _HISTORY_OFFSETS) for track in tracks)))
        history = dict(history_xy_m=frame.to_ego(past[..., :2]), history_heading_rad=frame.heading_to_ego(past[..., 2]),
                       history_valid=past_ok)
    rows, first = np.arange(len(tracks)), np.argmax(ok, axis=1)
    agents = Agents(id=np.array([t.id for t in tracks]), type=np.array([int(t.type) for t in tracks]),
                    xy_m=xy[rows, first], heading_rad=hd[rows, first],
                    length_m=np.array([t.length_m for t in tracks]), width_m=np.array([t.width_m for t in tracks]),
                    velocity_mps=vel[rows, first], **history)
    return agents, AgentFutures(xy_m=xy, heading_rad=hd, velocity_mps=vel, valid=ok)


def scenes_from_record(record: ScenarioRecord, config: DataConfig, report: LoadReport) -> list[Scene]:
    """Every sample of the record's grid that builds; the others counted by reason in `report`."""
    scenes = []
    for spec in record.samples:
        try:
            scenes.append(build_scene(record, spec.ego_id, spec.t0_step, config))
        except DataError as exc:
            report.samples_skipped[skip_reason(str(exc))] += 1
    return scenes


def skip_reason(message: str) -> str:
    for key in ("no lanelet within", "lies on no lanelet", "not recorded", "invalid scene"):
        if key in message:
            return key.replace(" ", "_")
    return "other"
