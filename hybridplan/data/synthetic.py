"""Hand-checkable synthetic scenes: the fixtures of every stage's unit tests.

Each builder returns a `Scene` in the ego frame (ego at the origin heading +x) with ground truth:
the ego drives its lane at constant speed unless told otherwise, agents move in straight lines
with constant acceleration (speed floored at 0). Lanes are 3.5 m wide unless told otherwise.

| builder | what it holds |
| --- | --- |
| `straight_road` | n parallel same-direction lanes, ego in lane 0 (the rightmost) |
| `curve` | one lane bending left on a circle |
| `lead_vehicle_braking` | a lead car ahead in the ego lane braking hard |
| `stopped_car` | a stopped car ahead in the ego lane |
| `junction_crossing` | a crossing road at x = 40 m with a car approaching from the right |
| `oncoming_lane` | two lanes, the left one opposite direction, with an oncoming car |
| `red_light` | a red light on the junction lane behind a stop line at x = 30 m |
| `light_turning_red` | the `red_light` layout with a light green at t0 that turns yellow, then red, in the horizon |
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hybridplan.lanegraph import polyline_length, project
from hybridplan.scene import (AGENT_FUTURE_STEPS, DT_S, FUTURE_TIMES_S, HISTORY_TIMES_S, AgentFutures, Agents,
                              AgentType, Command, EgoState, Frame, GroundTruth, Lane, LightState, MapData, Route,
                              Scene, TrafficLight)

LANE_WIDTH_M = 3.5
EGO_LENGTH_M = 4.8
EGO_WIDTH_M = 1.9


@dataclass(frozen=True)
class AgentSpec:
    """A straight-line mover: box centre, heading, speed and constant acceleration."""

    xy_m: tuple[float, float]
    heading_rad: float = 0.0
    speed_mps: float = 0.0
    accel_mps2: float = 0.0
    type: AgentType = AgentType.CAR
    length_m: float = 4.5
    width_m: float = 1.8


def lane_from_center(lane_id: int, center_xy_m: np.ndarray, width_m: float = LANE_WIDTH_M, **links) -> Lane:
    """A lane of constant width around a centerline (bounds offset along the normal)."""
    center = np.asarray(center_xy_m, dtype=np.float64)
    d = np.gradient(center, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    normal = np.column_stack([-d[:, 1], d[:, 0]])
    half = width_m / 2.0
    return Lane(lane_id, center + half * normal, center - half * normal, center, **links)


def straight(x0: float, x1: float, y: float, n: int = 41) -> np.ndarray:
    xs = np.linspace(x0, x1, n)
    return np.column_stack([xs, np.full(n, y)])


def _ego_on_path(path_xy: np.ndarray, speed_mps: float, accel_mps2: float = 0.0):
    """History and future poses along a polyline through the origin, at constant acceleration."""
    cum = polyline_length(path_xy)
    s_origin, _ = project(path_xy, np.zeros(2))

    def pose(t):
        if accel_mps2 < 0 and t > 0:
            t_stop = speed_mps / -accel_mps2
            tt = min(t, t_stop)
            s = speed_mps * tt + 0.5 * accel_mps2 * tt * tt
            v = max(0.0, speed_mps + accel_mps2 * t)
        else:
            s = speed_mps * t + (0.5 * accel_mps2 * t * t if t > 0 else 0.0)
            v = speed_mps + (accel_mps2 * t if t > 0 else 0.0)
        sq = s_origin + s
        x, y = np.interp(sq, cum, path_xy[:, 0]), np.interp(sq, cum, path_xy[:, 1])
        i = int(np.clip(np.searchsorted(cum, sq) - 1, 0, len(path_xy) - 2))
        dx, dy = path_xy[i + 1] - path_xy[i]
        return x, y, float(np.arctan2(dy, dx)), v

    hist = np.array([pose(t) for t in HISTORY_TIMES_S])
    fut = np.array([pose(t) for t in FUTURE_TIMES_S])
    return hist, fut


def _agent_tracks(specs: list[AgentSpec]):
    n = len(specs)
    t = np.arange(AGENT_FUTURE_STEPS) * DT_S
    xy = np.zeros((n, AGENT_FUTURE_STEPS, 2))
    vel = np.zeros((n, AGENT_FUTURE_STEPS, 2))
    heading = np.zeros((n, AGENT_FUTURE_STEPS))
    for i, a in enumerate(specs):
        d = np.array([np.cos(a.heading_rad), np.sin(a.heading_rad)])
        if a.accel_mps2 < 0:
            t_stop = a.speed_mps / -a.accel_mps2
            tt = np.minimum(t, t_stop)
        else:
            tt = t
        s = a.speed_mps * tt + 0.5 * a.accel_mps2 * tt ** 2
        v = np.maximum(0.0, a.speed_mps + a.accel_mps2 * t)
        xy[i] = np.asarray(a.xy_m) + s[:, None] * d
        vel[i] = v[:, None] * d
        heading[i] = a.heading_rad
    agents = Agents(np.arange(1, n + 1), np.array([int(a.type) for a in specs], dtype=np.int64),
                    xy[:, 0] if n else np.zeros((0, 2)), heading[:, 0], np.array([a.length_m for a in specs]),
                    np.array([a.width_m for a in specs]), vel[:, 0] if n else np.zeros((0, 2)))
    return agents, AgentFutures(xy, heading, vel, np.ones((n, AGENT_FUTURE_STEPS), dtype=bool))


def make_scene(name: str, lanes: list[Lane], route_ids: tuple[int, ...], ego_path_xy: np.ndarray,
               speed_mps: float = 10.0, accel_mps2: float = 0.0, agents: list[AgentSpec] | None = None,
               command: Command = Command.STRAIGHT, lights: tuple[TrafficLight, ...] = (),
               intersection_ids: frozenset[int] = frozenset(), speed_limit_mps: float = 15.0,
               light_states: np.ndarray | None = None, entry_ids: frozenset[int] = frozenset()) -> Scene:
    """Assemble a synthetic scene; the ego follows `ego_path_xy` through the origin. `light_states`
    (len(lights), 41) are the truth states over the horizon (default: the t0 states held)."""
    hist, fut = _ego_on_path(np.asarray(ego_path_xy, dtype=np.float64), speed_mps, accel_mps2)
    accel = np.full(len(HISTORY_TIMES_S), 0.0)
    ego = EgoState(hist[:, :2], hist[:, 2], hist[:, 3], accel, EGO_LENGTH_M, EGO_WIDTH_M)
    ag, futures = _agent_tracks(agents or [])
    by_id = {lane.id: lane for lane in lanes}
    route_xy = np.vstack([by_id[i].center_xy_m for i in route_ids])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(route_xy, axis=0), axis=1) > 1e-6])
    truth = GroundTruth(fut[:, :3], futures, Route(route_ids, route_xy[keep]), light_states=light_states)
    return Scene(scene_id=f"synthetic:{name}", frame=Frame(np.zeros(2), 0.0), ego=ego, agents=ag,
                 map=MapData(tuple(lanes), traffic_lights=lights, intersection_lane_ids=intersection_ids,
                             entry_lane_ids=entry_ids),
                 command=command, speed_limit_mps=speed_limit_mps, truth=truth, source=f"synthetic:{name}")


def _parallel_lanes(n: int, x0: float = -50.0, x1: float = 150.0) -> list[Lane]:
    lanes = []
    for k in range(n):
        lanes.append(lane_from_center(
            k + 1, straight(x0, x1, k * LANE_WIDTH_M),
            left_id=k + 2 if k + 1 < n else -1, right_id=k if k > 0 else -1))
    return lanes


def straight_road(n_lanes: int = 3, speed_mps: float = 10.0, accel_mps2: float = 0.0,
                  agents: list[AgentSpec] | None = None) -> Scene:
    lanes = _parallel_lanes(n_lanes)
    return make_scene("straight_road", lanes, (1,), lanes[0].center_xy_m, speed_mps, accel_mps2, agents)


def curve(radius_m: float = 60.0, speed_mps: float = 10.0) -> Scene:
    """One lane: 30 m straight behind the ego, then a left arc of `radius_m` starting at the origin."""
    back = straight(-30.0, 0.0, 0.0, 16)[:-1]
    ang = np.linspace(0.0, np.pi / 2, 60)
    arc = np.column_stack([radius_m * np.sin(ang), radius_m * (1 - np.cos(ang))])
    lane = lane_from_center(1, np.vstack([back, arc]))
    return make_scene("curve", [lane], (1,), lane.center_xy_m, speed_mps, command=Command.LEFT)


def lead_vehicle_braking(gap_m: float = 20.0, speed_mps: float = 12.0, brake_mps2: float = -5.0) -> Scene:
    lanes = _parallel_lanes(2)
    lead = AgentSpec((gap_m + 4.7, 0.0), speed_mps=speed_mps, accel_mps2=brake_mps2)
    return make_scene("lead_vehicle_braking", lanes, (1,), lanes[0].center_xy_m, speed_mps, agents=[lead])


def stopped_car(distance_m: float = 30.0, speed_mps: float = 10.0) -> Scene:
    lanes = _parallel_lanes(2)
    car = AgentSpec((distance_m, 0.0))
    return make_scene("stopped_car", lanes, (1,), lanes[0].center_xy_m, speed_mps, agents=[car])


def junction_crossing(speed_mps: float = 8.0) -> Scene:
    """Ego road along x (lanes 1 → 2 → 3, lane 2 inside the junction), crossing road along y at x = 40."""
    approach = lane_from_center(1, straight(-50.0, 33.0, 0.0), successors=(2,))
    inside = lane_from_center(2, straight(33.0, 47.0, 0.0, 8), successors=(3,), predecessors=(1,))
    exit_ = lane_from_center(3, straight(47.0, 150.0, 0.0), predecessors=(2,))
    ys = np.linspace(-60.0, 60.0, 41)
    cross = lane_from_center(4, np.column_stack([np.full_like(ys, 40.0), ys]))
    car = AgentSpec((40.0, -30.0), heading_rad=np.pi / 2, speed_mps=8.0)
    return make_scene("junction_crossing", [approach, inside, exit_, cross], (1, 2, 3), straight(-50.0, 150.0, 0.0),
                      speed_mps, agents=[car], intersection_ids=frozenset({2, 4}))


def entry_crossing(speed_mps: float = 10.0, entry_ids: frozenset[int] = frozenset({2}),
                   lights: tuple[TrafficLight, ...] = ()) -> Scene:
    """Ego road along x (lane 1); lane 2 along +y at x = 20 m starts at y = -25 m, where road users were
    seen entering the map (`entry_ids`): a car entering there at 8.8 m/s reaches y = 0 after 2.84 s."""
    ego_lane = lane_from_center(1, straight(-50.0, 150.0, 0.0))
    ys = np.linspace(-25.0, 60.0, 35)
    entry = lane_from_center(2, np.column_stack([np.full_like(ys, 20.0), ys]))
    return make_scene("entry_crossing", [ego_lane, entry], (1,), straight(-50.0, 150.0, 0.0), speed_mps,
                      lights=lights, entry_ids=frozenset(entry_ids))


def oncoming_lane(speed_mps: float = 10.0) -> Scene:
    """Lane 1 (ego, +x) and lane 2 on its left driving -x; an oncoming car in lane 2."""
    ego_lane = lane_from_center(1, straight(-50.0, 150.0, 0.0), left_id=2, left_same_direction=False)
    other = lane_from_center(2, straight(150.0, -50.0, LANE_WIDTH_M), left_id=1, left_same_direction=False)
    car = AgentSpec((80.0, LANE_WIDTH_M), heading_rad=np.pi, speed_mps=10.0)
    return make_scene("oncoming_lane", [ego_lane, other], (1,), ego_lane.center_xy_m, speed_mps, agents=[car])


def _light_layout():
    """Approach lane 1 up to the stop line at x = 30, junction lane 2 (controlled) to x = 45, exit lane 3."""
    approach = lane_from_center(1, straight(-50.0, 30.0, 0.0), successors=(2,))
    junction = lane_from_center(2, straight(30.0, 45.0, 0.0, 8), successors=(3,), predecessors=(1,))
    exit_ = lane_from_center(3, straight(45.0, 150.0, 0.0), predecessors=(2,))
    half = LANE_WIDTH_M / 2
    return [approach, junction, exit_], np.array([[30.0, half], [30.0, -half]])


def red_light(speed_mps: float = 8.0, state: LightState = LightState.RED) -> Scene:
    """A light in `state` (held over the horizon) governs junction lane 2 behind the stop line at x = 30."""
    lanes, stop_line = _light_layout()
    light = TrafficLight(2, state, stop_line)
    return make_scene("red_light", lanes, (1, 2, 3), straight(-50.0, 150.0, 0.0), speed_mps,
                      lights=(light,), intersection_ids=frozenset())


def light_turning_red(speed_mps: float = 8.0, yellow_at_s: float = 1.0, red_at_s: float = 2.0) -> Scene:
    """The `red_light` layout (light 7 governs junction lane 2 past the stop line at x = 30, as the loader
    writes SinD's lights), GREEN at t0 (what the planner sees); the truth turns YELLOW at `yellow_at_s`
    and RED at `red_at_s` (each clipped to the horizon)."""
    lanes, stop_line = _light_layout()
    t = np.arange(AGENT_FUTURE_STEPS) * DT_S
    states = np.where(t < yellow_at_s - 1e-9, LightState.GREEN,
                      np.where(t < red_at_s - 1e-9, LightState.YELLOW, LightState.RED)).astype(np.int64)
    light = TrafficLight(2, LightState(int(states[0])), stop_line, light_id=7)
    return make_scene("light_turning_red", lanes, (1, 2, 3), straight(-50.0, 150.0, 0.0), speed_mps,
                      lights=(light,), light_states=states[None], intersection_ids=frozenset({2}))


ALL_BUILDERS = {
    "straight_road": straight_road, "curve": curve, "lead_vehicle_braking": lead_vehicle_braking,
    "stopped_car": stopped_car, "junction_crossing": junction_crossing, "oncoming_lane": oncoming_lane,
    "red_light": red_light, "light_turning_red": light_turning_red,
}


def all_scenes() -> list[Scene]:
    return [build() for build in ALL_BUILDERS.values()]
