"""Map-side geometry of one scene, built once and reused for every candidate: lane areas, lane
neighbourhoods, route line, route-direction lanes; and the per-state ego-area flags.

Point-in-lane tests use shapely 2's vectorised `contains_xy` on prepared lane polygons, each
lane tested only on the points inside its bounding box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from hybridplan.geometry import locate_on_polylines
from hybridplan.lanegraph import LaneIndex
from hybridplan.scene import MapData, Route


def _lane_polygons(rings: list[np.ndarray]) -> tuple[list, list]:
    """(`shapely.make_valid(shapely.Polygon(ring))` of each ring, as `LaneIndex` builds lane polygons;
    their polygonal parts, for the area tests). Built in one vectorised call, with `make_valid` only
    for the invalid rings (a valid polygon is its own `make_valid`); a ring shapely cannot build is
    an empty polygon."""
    if not rings:
        return [], []
    try:
        idx = np.repeat(np.arange(len(rings)), [len(r) for r in rings])
        polys = shapely.polygons(shapely.linearrings(np.concatenate(rings), indices=idx))
        valid = shapely.is_valid(polys)
    except (shapely.errors.GEOSException, ValueError):
        polys, valid = [None] * len(rings), np.zeros(len(rings), dtype=bool)
    made = [p if ok else _made_valid(r) for p, ok, r in zip(polys, valid, rings)]
    return made, [p if ok else _areal(m) for p, ok, m in zip(polys, valid, made)]


def _made_valid(xy: np.ndarray):
    try:
        return shapely.make_valid(shapely.Polygon(xy))
    except (shapely.errors.GEOSException, ValueError):
        return shapely.Polygon()


def _areal(geom):
    """The union of the polygonal parts of a `make_valid` result (it may hold lines and points)."""
    parts = [g for g in shapely.get_parts(geom) if g.geom_type in ("Polygon", "MultiPolygon")]
    return shapely.union_all(parts) if parts else shapely.Polygon()


def _crop_line_lanes(lanes, links: str) -> set[int]:
    """Ids of the lanes with no `links` ("successors" / "predecessors") none of whose same-direction
    lateral neighbours has any either."""
    by_id = {lane.id: lane for lane in lanes}
    out = set()
    for lane in lanes:
        if getattr(lane, links):
            continue
        beside = [by_id.get(nid) for nid, same in ((lane.left_id, lane.left_same_direction),
                                                   (lane.right_id, lane.right_same_direction)) if nid >= 0 and same]
        if not any(n is not None and getattr(n, links) for n in beside):
            out.add(lane.id)
    return out


def map_edge_ends(lanes) -> set[int]:
    """Ids of the lanes whose end is the edge of the mapped area rather than a road end: no
    successor, and no same-direction lateral neighbour with a successor (a merge lane that ends
    beside a continuing lane is a real end; a crop line cuts every lane beside it)."""
    return _crop_line_lanes(lanes, "successors")


def map_edge_starts(lanes) -> set[int]:
    """Ids of the lanes whose start is the edge of the mapped area: no predecessor, and no
    same-direction lateral neighbour with a predecessor (a lane added beside a continuing lane
    really begins there)."""
    return _crop_line_lanes(lanes, "predecessors")


def _unit(d: np.ndarray) -> np.ndarray:
    norm = float(np.hypot(*d))
    return d / norm if norm > 1e-9 else np.array([1.0, 0.0])


def _edge_stubs(lane, length_m: float, at_end: bool, at_start: bool) -> list[np.ndarray]:
    """Rings continuing the lane's end edge forward along its last centerline direction and its start
    edge backward along its first one."""
    c = lane.center_xy_m
    out = []
    if at_end:
        d = _unit(c[-1] - c[-2])
        left, right = lane.left_xy_m[-1], lane.right_xy_m[-1]
        out.append(np.array([left, left + length_m * d, right + length_m * d, right]))
    if at_start:
        d = _unit(c[1] - c[0])
        left, right = lane.left_xy_m[0], lane.right_xy_m[0]
        out.append(np.array([left - length_m * d, left, right, right - length_m * d]))
    return out


class MapGeometry:
    """Lane polygons (prepared), their chain neighbourhoods and the intersection mask.

    With `map_edge_extension_m` > 0 every lane in `map_edge_ends` continues straight for that
    length past its end, and every lane in `map_edge_starts` back before its start: the files are
    crops of a larger road network, and a recorded car that drives on past the crop line (or is
    queued across the upstream one) has not left the road.
    """

    def __init__(self, map_data: MapData, map_edge_extension_m: float = 0.0):
        self.map = map_data
        self.lanes = list(map_data.lanes)
        self.lane_ids = np.array([lane.id for lane in self.lanes], dtype=np.int64)
        self.col = {int(lid): i for i, lid in enumerate(self.lane_ids)}
        self.map_edge_extension_m = float(map_edge_extension_m)
        extend = self.map_edge_extension_m > 0
        self.open_end_ids = map_edge_ends(self.lanes) if extend else set()
        self.open_start_ids = map_edge_starts(self.lanes) if extend else set()
        self._index_polygons, self.polygons = _lane_polygons([lane.polygon_xy_m for lane in self.lanes])
        owner, rings = [], []
        for i, lane in enumerate(self.lanes):
            if not self.polygons[i].is_empty:
                stubs = _edge_stubs(lane, self.map_edge_extension_m, lane.id in self.open_end_ids,
                                    lane.id in self.open_start_ids)
                owner += [i] * len(stubs)
                rings += stubs
        if rings:
            owner = np.array(owner)
            stubs = np.array(_lane_polygons(rings)[1], dtype=object)
            for i in np.unique(owner):
                self.polygons[i] = shapely.union_all([self.polygons[i], *stubs[owner == i]])
        n = len(self.lanes)
        geoms = np.array(self.polygons, dtype=object).reshape(n)
        shapely.prepare(geoms)
        bounds = shapely.bounds(geoms).reshape(n, 4)
        self.bounds = np.where(np.isnan(bounds), np.array([np.inf, np.inf, -np.inf, -np.inf]), bounds)
        # a lane, its predecessors and successors count as one lane for MULTIPLE_LANES
        nb = np.eye(n, dtype=np.float32)
        for i, lane in enumerate(self.lanes):
            for other in (*lane.successors, *lane.predecessors):
                j = self.col.get(int(other))
                if j is not None:
                    nb[i, j] = nb[j, i] = 1.0
        self.neighbourhood = nb
        self.intersection_mask = np.isin(self.lane_ids, list(map_data.intersection_lane_ids))
        self._lane_index: LaneIndex | None = None

    @property
    def lane_index(self) -> LaneIndex:
        """A `LaneIndex` of the lanes (their own polygons, without the map-edge stubs), built once."""
        if self._lane_index is None:
            self._lane_index = LaneIndex(self.lanes, self._index_polygons)
        return self._lane_index

    @property
    def lanes_by_id(self) -> dict:
        return {lane.id: lane for lane in self.lanes}

    def lanes_near(self, lo: np.ndarray, hi: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Indices of the lanes whose bounding box meets the box [lo, hi] grown by `margin_m`."""
        b = self.bounds
        return np.flatnonzero((b[:, 0] <= hi[0] + margin_m) & (b[:, 2] >= lo[0] - margin_m)
                              & (b[:, 1] <= hi[1] + margin_m) & (b[:, 3] >= lo[1] - margin_m))

    def membership_near(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lanes (L',), membership (P, L') bool) over the lanes whose bounding box meets the points';
        every other lane holds none of the points (strict interior, as shapely's contains)."""
        pts = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        if not len(pts) or not len(self.lanes):
            return np.zeros(0, dtype=np.int64), np.zeros((len(pts), 0), dtype=bool)
        x, y = pts[:, 0], pts[:, 1]
        near = self.lanes_near(pts.min(0), pts.max(0))
        out = np.zeros((len(pts), len(near)), dtype=bool)
        b = self.bounds
        for c, j in enumerate(near):
            x0, y0, x1, y1 = b[j]
            sel = np.flatnonzero((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1))
            if len(sel):
                out[sel, c] = shapely.contains_xy(self.polygons[j], x[sel], y[sel])
        return near, out

    def membership(self, xy_m: np.ndarray) -> np.ndarray:
        """(P, n_lanes) bool: point p lies inside lane j (strict interior, as shapely's contains)."""
        near, sub = self.membership_near(xy_m)
        out = np.zeros((len(sub), len(self.lanes)), dtype=bool)
        out[:, near] = sub
        return out

    def near_any_lane(self, xy_m: np.ndarray, tolerance_m: float) -> np.ndarray:
        """(P,) bool: point p lies within `tolerance_m` of some lane polygon."""
        pts = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(pts), dtype=bool)
        if not len(pts) or tolerance_m <= 0:
            return out
        b = self.bounds
        geoms = shapely.points(pts)
        for j in self.lanes_near(pts.min(0), pts.max(0), tolerance_m):
            sel = np.flatnonzero(~out & (pts[:, 0] >= b[j, 0] - tolerance_m) & (pts[:, 0] <= b[j, 2] + tolerance_m)
                                 & (pts[:, 1] >= b[j, 1] - tolerance_m) & (pts[:, 1] <= b[j, 3] + tolerance_m))
            if len(sel):
                out[sel] = shapely.dwithin(self.polygons[j], geoms[sel], tolerance_m)
        return out


class RouteGeometry:
    """The route a scoring mode uses: its centerline and the lanes that drive its direction.

    Route-direction lanes are the route's lanes and every lane reached from them through
    same-direction lateral links (NAVSIM's lanes of the route's roadblocks). A centerline that
    starts or ends in a lane cut by the map's crop line continues straight with that lane's stub.
    """

    def __init__(self, geom: MapGeometry, route: Route):
        self.route = route
        line = np.asarray(route.centerline_xy_m, dtype=np.float64)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(line, axis=0), axis=1) > 1e-6])
        line = line[keep]
        if len(line) < 2:
            line = np.vstack([line[:1], line[:1] + [1e-2, 0.0]])
        line = self._continue_past_map_edge(geom, route, line)
        self.centerline_xy_m = line
        self.line = shapely.LineString(line)
        shapely.prepare(self.line)
        self.length_m = float(self.line.length)
        by_id = {lane.id: lane for lane in geom.lanes}
        out = {i for i in route.lane_ids if i in by_id}
        todo = list(out)
        while todo:
            lane = by_id[todo.pop()]
            for nid, same in ((lane.left_id, lane.left_same_direction), (lane.right_id, lane.right_same_direction)):
                if nid >= 0 and same and nid not in out and nid in by_id:
                    out.add(nid)
                    todo.append(nid)
        self.direction_ids = frozenset(out)
        self.direction_mask = np.isin(geom.lane_ids, sorted(out))

    @staticmethod
    def _continue_past_map_edge(geom: MapGeometry, route: Route, line: np.ndarray) -> np.ndarray:
        """The centerline, continued straight past its last lane's end and before its first lane's
        start where those are crop lines (and the line reaches them)."""
        if not route.lane_ids:
            return line
        ext = geom.map_edge_extension_m
        first, last = int(route.lane_ids[0]), int(route.lane_ids[-1])
        if last in geom.open_end_ids and np.hypot(*(line[-1] - geom.lanes[geom.col[last]].center_xy_m[-1])) <= 1.0:
            line = np.vstack([line, line[-1] + ext * _unit(line[-1] - line[-2])])
        if first in geom.open_start_ids and np.hypot(*(line[0] - geom.lanes[geom.col[first]].center_xy_m[0])) <= 1.0:
            line = np.vstack([line[0] - ext * _unit(line[1] - line[0]), line])
        return line

    def project(self, xy_m: np.ndarray) -> np.ndarray:
        """Arclength along the centerline of the closest point to each point (..., 2)
        (`shapely.line_locate_point`)."""
        return self._locate(xy_m)[0]

    def distance(self, xy_m: np.ndarray) -> np.ndarray:
        """Unsigned distance (...,) of points (..., 2) from the centerline (`shapely.distance`)."""
        return self._locate(xy_m)[1]

    def locate(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(arclength, distance, heading of the centerline there) of finite points (..., 2)."""
        shape = np.shape(xy_m)[:-1]
        s, d, seg = self._on_line(np.asarray(xy_m, dtype=np.float64).reshape(-1, 2))
        step = self.centerline_xy_m[seg + 1] - self.centerline_xy_m[seg]
        return s.reshape(shape), d.reshape(shape), np.arctan2(step[:, 1], step[:, 0]).reshape(shape)

    def _locate(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shape = np.shape(xy_m)[:-1]
        pts = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(pts)):
            geoms = shapely.points(pts)
            return (shapely.line_locate_point(self.line, geoms).reshape(shape),
                    shapely.distance(self.line, geoms).reshape(shape))
        s, d, _ = self._on_line(pts)
        return s.reshape(shape), d.reshape(shape)

    def _on_line(self, pts: np.ndarray):
        n_seg = np.array([len(self.centerline_xy_m) - 1])
        return locate_on_polylines(self.centerline_xy_m, np.zeros(1), n_seg, pts, np.zeros(len(pts)))


@dataclass(frozen=True)
class AreaFlags:
    """Per-state ego-area flags, each (K, T) bool."""

    non_drivable: np.ndarray
    multiple_lanes: np.ndarray
    oncoming: np.ndarray
    in_intersection: np.ndarray


def area_flags(geom: MapGeometry, route: RouteGeometry, corners_xy_m: np.ndarray, centre_xy_m: np.ndarray,
               drivable_tolerance_m: float = 0.0) -> AreaFlags:
    """Flags of K×T ego boxes from their corners (K, T, 4, 2) and centres (K, T, 2).

    - NON_DRIVABLE: some corner lies in no lane and farther than `drivable_tolerance_m` from
      every lane (the tolerance absorbs sub-millimetre gaps between adjacent lanelets).
    - MULTIPLE_LANES: no lane whose neighbourhood (itself, predecessors, successors) holds every
      on-road corner.
    - ONCOMING: the centre lies in no route-direction lane (NAVSIM: in no lane of the route's
      roadblocks), off the road included; never set for a route with no lane on the map (the
      straight fallback route).
    - IN_INTERSECTION: the centre lies in an intersection lane.
    """
    k, t = centre_xy_m.shape[:2]
    pts = np.concatenate([corners_xy_m, centre_xy_m[:, :, None, :]], axis=2).reshape(-1, 2)
    near, sub = geom.membership_near(pts)
    member = sub.reshape(k, t, 5, -1)
    corner_in = member[:, :, :4]
    centre_in = member[:, :, 4]
    on_road = corner_in.any(-1)
    off = ~on_road
    if drivable_tolerance_m > 0 and off.any():
        idx = np.nonzero(off)
        off[idx] = ~geom.near_any_lane(corners_xy_m[idx], drivable_tolerance_m)
    non_drivable = off.any(-1)
    if len(near):
        # a lane holding the corners is a near lane or one of their predecessors / successors;
        # a lane next to no near lane holds no on-road corner
        hood = geom.neighbourhood[near]                                       # (L', n_lanes)
        cols = np.flatnonzero(hood.any(axis=0))
        in_hood = (corner_in.astype(np.float32) @ hood[:, cols]) > 0          # (K, T, 4, L'')
        held = (in_hood | ~on_road[..., None]).all(axis=2)                    # (K, T, L'')
        multiple = on_road.any(-1) & ~held.any(-1)
        oncoming = ~(centre_in & route.direction_mask[near]).any(-1)
        inter = (centre_in & geom.intersection_mask[near]).any(-1)
    else:
        multiple = inter = np.zeros((k, t), dtype=bool)
        oncoming = np.ones((k, t), dtype=bool)
    oncoming &= bool(route.direction_ids)
    return AreaFlags(non_drivable, multiple, oncoming, inter)
