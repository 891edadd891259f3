"""Traffic lights for the scorer: the area past each stop line, which steps count as red, TLC.

A `TrafficLight` row governs one lane and carries its stop line. The light's **area** is what a
car enters by crossing that line: the governed lane's successors when the line lies at the
lane's end (CommonRoad puts the line, and the light reference, on the incoming lanelet), else
the part of the governed lane beyond the line. As NAVSIM, which counts red lane connectors of
the route's roadblocks only, a row counts when its lane is a route-direction lane: the lights
of a crossing road, whose junction lanes the ego drives across on green, never count.

Which steps are red:
- eval: the recorded states (`Scene.light_states_at`), red only (NAVSIM: yellow never fails TLC);
- what the planner knows at t0 (rank mode, the reference proposals' stops): the t0 state held
  for the horizon, and a yellow light counts as red when the ego can stop before its line at
  `lights.yellow_stop_decel_mps2`, as green when it cannot (it is committed).

TLC is 0 when the ego box enters a light's area at a step where that light is red: it overlaps
the area at step t and did not at step t - 1. A box already in the area at t = 0 has not
entered it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from hybridplan.scene import AGENT_FUTURE_STEPS, LightState, Scene
from hybridplan.scoring.config import LightsConfig
from hybridplan.scoring.geometry import MapGeometry, RouteGeometry

_HALF_PLANE_M = 1e3
"""Reach of the half-plane beyond a stop line that clips the governed lane."""


@dataclass(frozen=True)
class LightAreas:
    """J counted light rows: their index in `map.traffic_lights`, area (prepared; None where the map
    holds none of it), the arclength of the stop line along the route, and whether the governed
    lane is on the route."""

    rows: np.ndarray
    polygons: list
    bounds: np.ndarray
    stop_s_m: np.ndarray
    on_route: np.ndarray

    def __len__(self) -> int:
        return len(self.rows)


def _beyond(lane_polygon, line_xy: np.ndarray, direction: np.ndarray):
    """The part of `lane_polygon` on the side of the line through `line_xy` that `direction` points to."""
    m = line_xy.mean(axis=0)
    e = line_xy[1] - line_xy[0]
    e = e / max(float(np.hypot(*e)), 1e-9)
    n = np.array([-e[1], e[0]])
    if n @ direction < 0:
        n = -n
    r = _HALF_PLANE_M
    half = shapely.Polygon([m - r * e, m + r * e, m + r * e + r * n, m - r * e + r * n])
    return shapely.intersection(lane_polygon, half)


def light_areas(scene: Scene, geom: MapGeometry, route: RouteGeometry, cfg: LightsConfig) -> LightAreas:
    """The counted rows of `scene.map.traffic_lights` and their areas."""
    rows, polys, stop_s, on_route = [], [], [], []
    route_ids = set(route.route.lane_ids)
    for i, tl in enumerate(scene.map.traffic_lights):
        if tl.lane_id not in route.direction_ids:
            continue
        lane = geom.lanes[geom.col[tl.lane_id]]
        mid = tl.stop_line_xy_m.mean(axis=0)
        if np.hypot(*(mid - lane.center_xy_m[-1])) <= cfg.stop_line_at_end_m:
            parts = [geom.polygons[geom.col[j]] for j in lane.successors if j in geom.col]
            area = shapely.union_all(parts) if parts else shapely.Polygon()
        else:
            c = lane.center_xy_m
            j = int(np.argmin(np.linalg.norm(c - mid, axis=1)))
            direction = c[min(j + 1, len(c) - 1)] - c[max(j - 1, 0)]
            area = _beyond(geom.polygons[geom.col[tl.lane_id]], tl.stop_line_xy_m, direction)
        if area.is_empty or area.area <= 0:
            area = None
        else:
            shapely.prepare(area)
        rows.append(i)
        polys.append(area)
        stop_s.append(float(route.project(mid[None])[0]))
        on_route.append(tl.lane_id in route_ids)
    bounds = np.array([shapely.bounds(a) if a is not None else [np.inf, np.inf, -np.inf, -np.inf] for a in polys])
    return LightAreas(np.array(rows, dtype=np.int64), polys, bounds.reshape(-1, 4), np.array(stop_s),
                      np.array(on_route, dtype=bool))


def red_known_at_t0(scene: Scene, areas: LightAreas, route: RouteGeometry, cfg: LightsConfig) -> np.ndarray:
    """(J,) what the planner knows at t0: red, or yellow with room to stop before the line."""
    if not len(areas):
        return np.zeros(0, dtype=bool)
    state = np.array([int(scene.map.traffic_lights[i].state) for i in areas.rows])
    front_s = float(route.project(np.zeros((1, 2)))[0]) + scene.ego.length_m / 2
    speed = max(scene.ego.speed_mps, 0.0)
    can_stop = areas.stop_s_m - front_s >= speed * speed / (2.0 * cfg.yellow_stop_decel_mps2)
    return (state == LightState.RED) | ((state == LightState.YELLOW) & can_stop)


def red_steps(scene: Scene, areas: LightAreas, route: RouteGeometry, cfg: LightsConfig, mode: str) -> np.ndarray:
    """(J, 41) red per counted row and step: recorded red in eval mode, the t0 knowledge held in rank mode."""
    if mode == "eval":
        states = scene.light_states_at(np.arange(AGENT_FUTURE_STEPS))[areas.rows]
        return states == LightState.RED
    return np.repeat(red_known_at_t0(scene, areas, route, cfg)[:, None], AGENT_FUTURE_STEPS, axis=1)


def red_light_entries(areas: LightAreas, red: np.ndarray, corners_xy_m: np.ndarray) -> np.ndarray:
    """(K, T) bool: the ego box enters a light's area at a step where that light is red."""
    k, t = corners_xy_m.shape[:2]
    out = np.zeros((k, t), dtype=bool)
    if not len(areas):
        return out
    lo, hi = corners_xy_m.min(axis=(0, 1, 2)), corners_xy_m.max(axis=(0, 1, 2))
    live = [j for j in range(len(areas)) if red[j].any() and areas.bounds[j, 0] <= hi[0] and areas.bounds[j, 2] >= lo[0]
            and areas.bounds[j, 1] <= hi[1] and areas.bounds[j, 3] >= lo[1]]
    if not live:
        return out
    boxes = shapely.polygons(corners_xy_m.reshape(-1, 4, 2)).reshape(k, t)
    for j in live:
        inside = shapely.intersects(areas.polygons[j], boxes)
        out[:, 1:] |= inside[:, 1:] & ~inside[:, :-1] & red[j, 1:]
    return out
