"""Lane-graph queries shared by the loader (truth route) and the planner (route from a command).

Works on `Lane` objects in any one frame. A route is a lane sequence where each step is either a
successor link or a lateral move to a same-direction neighbour (a lane change); its centerline
follows each lane from where the ego entered it to where it left it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping

import numpy as np
import shapely
from shapely import STRtree

from hybridplan.geometry import locate_on_polylines
from hybridplan.scene import Command, Lane, Route, wrap_angle


def polyline_length(xy: np.ndarray) -> np.ndarray:
    """Cumulative arclength (N,) of a polyline (N, 2)."""
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def heading_at(xy: np.ndarray, s: float) -> float:
    """Heading of polyline `xy` at arclength `s`."""
    cum = polyline_length(xy)
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(xy) - 2))
    d = xy[i + 1] - xy[i]
    return float(np.arctan2(d[1], d[0]))


def lane_start_heading(center_xy_m: np.ndarray, along_m: float = 1.0) -> float:
    """A lane's direction where it starts: the heading `along_m` in (at most half its length), so a
    sliver of a first segment does not decide it."""
    return heading_at(center_xy_m, min(along_m, float(polyline_length(center_xy_m)[-1]) / 2))


def point_at(xy: np.ndarray, s: float) -> np.ndarray:
    cum = polyline_length(xy)
    s = float(np.clip(s, 0.0, cum[-1]))
    return np.array([np.interp(s, cum, xy[:, 0]), np.interp(s, cum, xy[:, 1])])


def project(xy: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """Arclength of the closest point of polyline `xy` to `point`, and the distance to it: the scorer's
    `hybridplan.geometry.locate_on_polylines` on one polyline (GEOS' numbers)."""
    s, d, _ = locate_on_polylines(xy, np.zeros(1), np.array([len(xy) - 1]), point, np.zeros(1))
    return float(s[0]), float(d[0])


class LaneIndex:
    """Spatial index of lane polygons for point-in-lane queries.

    `polygons` (one per lane, each `shapely.make_valid` of the lane's `polygon_xy_m`) saves building
    them again where the caller has them (the scorer's `MapGeometry`)."""

    def __init__(self, lanes: Iterable[Lane], polygons: list | None = None):
        self.lanes: list[Lane] = list(lanes)
        self.by_id: dict[int, Lane] = {lane.id: lane for lane in self.lanes}
        polys = polygons if polygons is not None else [shapely.make_valid(shapely.Polygon(lane.polygon_xy_m))
                                                       for lane in self.lanes]
        self.polygons = polys
        self.tree = STRtree(polys)

    def lanes_at(self, xy: np.ndarray) -> list[list[int]]:
        """For each point (N, 2), the ids of the lanes whose area contains it."""
        points = shapely.points(np.asarray(xy, dtype=np.float64))
        pairs = self.tree.query(points, predicate="intersects")
        out: list[list[int]] = [[] for _ in range(len(points))]
        for p, g in zip(*pairs):
            out[p].append(self.lanes[g].id)
        return out

    def best_lane(self, xy: np.ndarray, heading_rad: float, max_heading_diff_rad: float = np.pi / 2,
                  search_m: float = 2.0) -> int | None:
        """The lane at `xy` whose direction best matches `heading_rad`: among the lanes containing it,
        else among those within `search_m`; a lane more than `max_heading_diff_rad` off the heading
        (one running the other way) is never taken, so None when no lane is aligned."""
        xy = np.asarray(xy, dtype=np.float64)
        for candidates in (self.lanes_at(xy[None])[0], self._lanes_near(xy, search_m)):
            diffs = {lid: abs(float(wrap_angle(_lane_heading_near(self.by_id[lid], xy) - heading_rad)))
                     for lid in candidates}
            aligned = [lid for lid, d in diffs.items() if d <= max_heading_diff_rad]
            if aligned:
                return min(aligned, key=diffs.__getitem__)
        return None

    def _lanes_near(self, xy: np.ndarray, radius_m: float) -> list[int]:
        hits = self.tree.query(shapely.points(xy), predicate="dwithin", distance=radius_m)
        return [self.lanes[g].id for g in np.atleast_1d(hits)]


def _lane_heading_near(lane: Lane, xy: np.ndarray) -> float:
    s, _ = project(lane.center_xy_m, np.asarray(xy))
    return float(wrap_angle(heading_at(lane.center_xy_m, s)))


def _lateral_neighbours(lane: Lane) -> set[int]:
    out = set()
    if lane.left_id >= 0 and lane.left_same_direction:
        out.add(lane.left_id)
    if lane.right_id >= 0 and lane.right_same_direction:
        out.add(lane.right_id)
    return out


@dataclass
class LaneTrace:
    """Lanes visited in order, and for each move the point where it happened (and its index in the path)."""

    lane_ids: list[int]
    move_points: list[np.ndarray]
    points_off_lane: int
    move_index: list[int] = field(default_factory=list)


def trace_lanes(index: LaneIndex, xy: np.ndarray, heading_rad: np.ndarray) -> LaneTrace:
    """Follow a driven path through the lane graph, preferring the current lane, then its successors,
    then its same-direction neighbours, then any lane aligned with the motion."""
    containing = index.lanes_at(xy)
    seq: list[int] = []
    moves: list[np.ndarray] = []
    at: list[int] = []
    off = 0
    for k, lanes in enumerate(containing):
        if not lanes:
            off += 1
            continue
        if seq and seq[-1] in lanes:
            continue
        choice = None
        if seq:
            cur = index.by_id[seq[-1]]
            for group in (set(cur.successors), _lateral_neighbours(cur)):
                hit = [lid for lid in lanes if lid in group]
                if hit:
                    choice = hit[0]
                    break
        if choice is None:
            choice = min(lanes, key=lambda lid: abs(wrap_angle(_lane_heading_near(index.by_id[lid], xy[k])
                                                              - heading_rad[k])))
        if seq and choice in seq:
            continue
        seq.append(choice)
        moves.append(np.asarray(xy[k], dtype=np.float64))
        at.append(k)
    return LaneTrace(seq, moves, off, at)


def through_intersections(lanes: Mapping[int, Lane], trace: LaneTrace, xy: np.ndarray,
                          inside_ids: Iterable[int]) -> LaneTrace:
    """`trace` with each run of lanes inside an intersection replaced by the one intersection lane that
    links the lane before the run to the lane after it (successor links), the one closest to the path.

    Intersection lanelets overlap, so a traced path hops between crossing lanelets of other approaches;
    the lane graph says which single lanelet joins the two roads. A run at the start or the end of the
    trace needs only the link it has (a trace wholly inside: none); a run with no linking lane is kept.
    """
    inside = set(inside_ids)
    ids, points, index = list(trace.lane_ids), list(trace.move_points), list(trace.move_index)
    i = 0
    while i < len(ids):
        if ids[i] not in inside:
            i += 1
            continue
        j = i
        while j < len(ids) and ids[j] in inside:
            j += 1
        before = ids[i - 1] if i > 0 else None
        after = ids[j] if j < len(ids) else None
        candidates = [lid for lid in inside if lid in lanes
                      and (before is None or lid in lanes[before].successors)
                      and (after is None or after in lanes[lid].successors)]
        if not candidates:
            i = j
            continue
        path = xy[index[i]: index[j] + 1 if j < len(ids) else len(xy)][::5]  # a point per 0.5 s is enough
        best = min(sorted(candidates), key=lambda lid: float(np.mean(_distances(lanes[lid].center_xy_m, path))))
        ids[i:j], points[i:j], index[i:j] = [best], [points[i]], [index[i]]
        i += 1
    return LaneTrace(ids, points, trace.points_off_lane, index)


def _distances(line_xy: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
    """Distance (P,) of each point to a polyline (as `project`, for many points at once)."""
    a, ab = line_xy[:-1], np.diff(line_xy, axis=0)
    rel = points_xy[:, None, :] - a[None]
    t = np.clip((rel * ab).sum(axis=2) / np.maximum((ab * ab).sum(axis=1), 1e-12), 0.0, 1.0)
    return np.min(np.linalg.norm(rel - t[..., None] * ab, axis=2), axis=1)


def _pick_successor(lanes: Mapping[int, Lane], lane: Lane, command: Command) -> int | None:
    options = [sid for sid in lane.successors if sid in lanes]
    if not options:
        return None
    end_heading = heading_at(lane.center_xy_m, polyline_length(lane.center_xy_m)[-1])

    def turn(sid: int) -> float:
        c = lanes[sid].center_xy_m
        return float(wrap_angle(heading_at(c, polyline_length(c)[-1]) - end_heading))

    if command == Command.LEFT:
        return max(options, key=turn)
    if command == Command.RIGHT:
        return min(options, key=turn)
    return min(options, key=lambda sid: abs(turn(sid)))


def build_route(lanes: Mapping[int, Lane], lane_ids: list[int], move_points: list[np.ndarray],
                start_xy: np.ndarray, min_length_m: float, command: Command = Command.STRAIGHT) -> Route:
    """Route centerline through `lane_ids`, extended along successors to `min_length_m` past `start_xy`.

    `move_points[i]` is where the path entered lane i (move_points[0] is unused); a lateral move cuts
    the centerline at the projections of that point, a successor move joins lanes end to start.
    """
    seq = list(lane_ids)
    moves = list(move_points)
    pieces: list[np.ndarray] = []
    entry_s = project(lanes[seq[0]].center_xy_m, np.asarray(start_xy))[0]
    for i, lid in enumerate(seq):
        center = lanes[lid].center_xy_m
        cum = polyline_length(center)
        exit_s = cum[-1]
        if i + 1 < len(seq) and seq[i + 1] not in lanes[lid].successors:
            exit_s = max(entry_s, project(center, moves[i + 1])[0])
        pieces.append(_substring(center, cum, entry_s, exit_s))
        if i + 1 < len(seq):
            nxt = lanes[seq[i + 1]].center_xy_m
            entry_s = 0.0 if seq[i + 1] in lanes[lid].successors else project(nxt, moves[i + 1])[0]
    line = _join(pieces)
    while polyline_length(line)[-1] < min_length_m:
        nxt = _pick_successor(lanes, lanes[seq[-1]], command)
        if nxt is None or nxt in seq:
            break
        seq.append(nxt)
        line = _join([line, lanes[nxt].center_xy_m])
    # keep a little of the lane behind the start so projections at t0 are well defined
    first = lanes[seq[0]].center_xy_m
    s0 = project(first, np.asarray(start_xy))[0]
    back = _substring(first, polyline_length(first), max(0.0, s0 - 10.0), s0)
    if polyline_length(back)[-1] > 0.1:
        line = _join([back, line])
    return Route(tuple(seq), line)


def route_from_command(lanes: Mapping[int, Lane], index: LaneIndex, xy: np.ndarray, heading_rad: float,
                       command: Command, min_length_m: float) -> Route | None:
    """A navigation route as a planner would have it: the ego's lane, then successors chosen by command."""
    start = index.best_lane(xy, heading_rad)
    if start is None:
        return None
    return build_route(lanes, [start], [np.asarray(xy)], xy, min_length_m, command)


def _substring(xy: np.ndarray, cum: np.ndarray, s_start: float, s_end: float) -> np.ndarray:
    s_end = max(s_start, s_end)
    inner = (cum > s_start) & (cum < s_end)
    start = np.array([np.interp(s_start, cum, xy[:, 0]), np.interp(s_start, cum, xy[:, 1])])
    end = np.array([np.interp(s_end, cum, xy[:, 0]), np.interp(s_end, cum, xy[:, 1])])
    return np.vstack([start, xy[inner], end])


def _join(pieces: list[np.ndarray]) -> np.ndarray:
    pts = np.vstack(pieces)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-3])
    pts = pts[keep]
    if len(pts) < 2:
        pts = np.vstack([pts[:1], pts[:1] + [1e-2, 0.0]])
    return pts


def command_from_route(centerline_xy_m: np.ndarray, origin_xy_m: np.ndarray, heading_rad: float,
                       lookahead_m: float, turn_heading_rad: float, min_route_ahead_m: float) -> Command:
    """LEFT/RIGHT when the route heading `lookahead_m` ahead differs from the heading at the ego by
    more than `turn_heading_rad`; STRAIGHT otherwise; UNKNOWN with too little route ahead."""
    cum = polyline_length(centerline_xy_m)
    s0, _ = project(centerline_xy_m, np.asarray(origin_xy_m))
    ahead = cum[-1] - s0
    if ahead < min_route_ahead_m:
        return Command.UNKNOWN
    h0 = heading_at(centerline_xy_m, s0)
    h1 = heading_at(centerline_xy_m, min(cum[-1], s0 + lookahead_m))
    turn = float(wrap_angle(h1 - h0))
    if turn > turn_heading_rad:
        return Command.LEFT
    if turn < -turn_heading_rad:
        return Command.RIGHT
    return Command.STRAIGHT


def intersection_lanes(lanes: Iterable[Lane]) -> set[int]:
    """Lanes whose centerline crosses the centerline of a lane it is not linked to.

    2018b files mark no intersections; a lane crossing an unrelated lane (not a predecessor,
    successor, neighbour, or a sibling sharing a predecessor or successor) is taken to be
    part of an intersection.
    """
    lanes = list(lanes)
    lines = [shapely.LineString(lane.center_xy_m) for lane in lanes]
    tree = STRtree(lines)
    out: set[int] = set()
    for i, j in zip(*tree.query(lines, predicate="crosses")):
        if i >= j:
            continue
        a, b = lanes[i], lanes[j]
        linked = ({b.id} & ({*a.successors, *a.predecessors, a.left_id, a.right_id})
                  or set(a.predecessors) & set(b.predecessors) or set(a.successors) & set(b.successors))
        if not linked:
            out.update((a.id, b.id))
    return out
