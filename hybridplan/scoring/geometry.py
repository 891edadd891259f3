"""Map-side geometry of one scene, built once and reused for every candidate: lane areas, lane
neighbourhoods, route line, route-direction lanes; and the per-state ego-area flags.

Point-in-lane tests use shapely 2's vectorised `contains_xy` on prepared lane polygons, each
lane tested only on the points inside its bounding box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numba import njit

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
        self._edges = _EdgeIndex(geoms, self.bounds)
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
        near = self.lanes_near(pts.min(0), pts.max(0))
        out = np.zeros((len(pts), len(near)), dtype=bool)
        x, y = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
        start, idx = _points_in_boxes(x, y, np.ascontiguousarray(self.bounds[near]))
        inside = self._edges.interior(x, y, near, start, idx)
        col = np.repeat(np.arange(len(near)), np.diff(start))      # the lane column of each (point, box) pair
        out[idx, col] = inside == 1
        for c in np.unique(col[inside < 0]):                       # the rare points the compiled test leaves
            unsure = idx[start[c]:start[c + 1]][inside[start[c]:start[c + 1]] < 0]
            out[unsure, c] = shapely.contains_xy(self.polygons[near[c]], x[unsure], y[unsure])
        return near, out

    def membership(self, xy_m: np.ndarray) -> np.ndarray:
        """(P, n_lanes) bool: point p lies inside lane j (strict interior, as shapely's contains)."""
        near, sub = self.membership_near(xy_m)
        out = np.zeros((len(sub), len(self.lanes)), dtype=bool)
        out[:, near] = sub
        return out

    def near_any_lane(self, xy_m: np.ndarray, tolerance_m: float) -> np.ndarray:
        """(P,) bool: point p lies within `tolerance_m` of some lane polygon (shapely's `dwithin`)."""
        pts = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(pts), dtype=bool)
        if not len(pts) or tolerance_m <= 0:
            return out
        near = self.lanes_near(pts.min(0), pts.max(0), tolerance_m)
        grown = self.bounds[near] + np.array([-tolerance_m, -tolerance_m, tolerance_m, tolerance_m])
        x, y = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
        start, idx = _points_in_boxes(x, y, np.ascontiguousarray(grown))
        within = self._edges.within(x, y, near, start, idx, tolerance_m)
        out[idx[within == 1]] = True
        col = np.repeat(np.arange(len(near)), np.diff(start))
        for c in np.unique(col[within < 0]):                       # the rare points the compiled test leaves
            sel = idx[start[c]:start[c + 1]]
            unsure = sel[(within[start[c]:start[c + 1]] < 0) & ~out[sel]]
            if len(unsure):
                out[unsure] = shapely.dwithin(self.polygons[near[c]], shapely.points(pts[unsure]), tolerance_m)
        return out


@njit(cache=True)
def _points_in_boxes(x, y, boxes):
    """Which points lie in each closed box (x0, y0, x1, y1): the points of box j are
    `index[start[j]:start[j + 1]]`, in increasing order."""
    n_box, n_pts = boxes.shape[0], x.shape[0]
    start = np.zeros(n_box + 1, dtype=np.int64)
    for j in range(n_box):
        x0, y0, x1, y1 = boxes[j, 0], boxes[j, 1], boxes[j, 2], boxes[j, 3]
        count = 0
        for i in range(n_pts):
            if x[i] >= x0 and x[i] <= x1 and y[i] >= y0 and y[i] <= y1:
                count += 1
        start[j + 1] = start[j] + count
    index = np.empty(start[n_box], dtype=np.int64)
    for j in range(n_box):
        x0, y0, x1, y1 = boxes[j, 0], boxes[j, 1], boxes[j, 2], boxes[j, 3]
        w = start[j]
        for i in range(n_pts):
            if x[i] >= x0 and x[i] <= x1 and y[i] >= y0 and y[i] <= y1:
                index[w] = i
                w += 1
    return start, index


class _EdgeIndex:
    """The rings' edges of every lane polygon, bucketed by y in slabs, for two compiled tests that give
    shapely's answers or none: `interior`, GEOS' own point-in-area test (`IndexedPointInAreaLocator`: a
    ray-crossing count with its orientation filter), and `within`, the distance to the edges against a
    tolerance. A point either cannot decide is left to shapely."""

    def __init__(self, polygons: np.ndarray, bounds: np.ndarray):
        parts, part_lane = shapely.get_parts(polygons, return_index=True)
        rings, ring_part = shapely.get_rings(parts, return_index=True)
        coords, coord_ring = shapely.get_coordinates(rings, return_index=True)
        # an edge joins consecutive coordinates of one ring (rings are closed)
        same = coord_ring[1:] == coord_ring[:-1]
        self.edges = np.ascontiguousarray(np.concatenate([coords[:-1][same], coords[1:][same]], axis=1))
        lane = part_lane[ring_part[coord_ring[:-1][same]]] if len(coords) else np.zeros(0, dtype=np.int64)
        self.slab_first, self.slab_y0, self.slab_h, self.slab_n, self.slab_start, self.slab_edges = _edge_slabs(
            self.edges, np.ascontiguousarray(lane, dtype=np.int64), np.ascontiguousarray(bounds), len(bounds))

    def interior(self, x: np.ndarray, y: np.ndarray, lanes: np.ndarray, start: np.ndarray,
                 idx: np.ndarray) -> np.ndarray:
        """For the points `idx[start[c]:start[c + 1]]` of each lane `lanes[c]`: 1 in its interior,
        0 on its boundary or outside, -1 undecided."""
        return _interior(x, y, np.ascontiguousarray(lanes, dtype=np.int64), start, idx, self.edges, self.slab_first,
                         self.slab_y0, self.slab_h, self.slab_n, self.slab_start, self.slab_edges)

    def within(self, x: np.ndarray, y: np.ndarray, lanes: np.ndarray, start: np.ndarray, idx: np.ndarray,
               tolerance_m: float) -> np.ndarray:
        """For the points `idx[start[c]:start[c + 1]]` of each lane `lanes[c]`: 1 within `tolerance_m` of
        it (inside included), 0 farther, -1 undecided (a distance to its edges within `DISTANCE_SLACK_M`
        of the tolerance, where rounding could decide, or an undecided inside test)."""
        return _within(x, y, np.ascontiguousarray(lanes, dtype=np.int64), start, idx, float(tolerance_m), self.edges,
                       self.slab_first, self.slab_y0, self.slab_h, self.slab_n, self.slab_start, self.slab_edges)


DISTANCE_SLACK_M = 1e-9
"""A distance this close to the tolerance is left to shapely (rounding of ours and GEOS' is ~1e-13 m)."""


@njit(cache=True)
def _within(x, y, lanes, start, idx, tol, edges, slab_first, slab_y0, slab_h, slab_n, slab_start, slab_edges):
    """`_EdgeIndex.within`: the least distance to the edges of the slabs that the band y ± tolerance meets
    (every edge that close is listed there), then, beyond the tolerance, the inside test."""
    out = np.empty(idx.shape[0], dtype=np.int8)
    reach = tol + DISTANCE_SLACK_M
    for c in range(lanes.shape[0]):
        j = lanes[c]
        for w in range(start[c], start[c + 1]):
            px, py = x[idx[w]], y[idx[w]]
            g0 = slab_first[j] + _slab(py - reach, slab_y0[j], slab_h[j], slab_n[j])
            g1 = slab_first[j] + _slab(py + reach, slab_y0[j], slab_h[j], slab_n[j])
            best = np.inf
            for m in range(slab_start[g0], slab_start[g1 + 1]):
                e = slab_edges[m]
                best = min(best, _point_to_segment(px, py, edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]))
            if best < tol - DISTANCE_SLACK_M:
                out[w] = 1
            elif best > reach:          # farther than the tolerance from the boundary: inside or not at all
                out[w] = _in_area(px, py, j, edges, slab_first, slab_y0, slab_h, slab_n, slab_start, slab_edges)
            else:
                out[w] = -1
    return out


@njit(cache=True, inline="always")
def _point_to_segment(px, py, ax, ay, bx, by):
    """Distance from p to segment a-b (GEOS' `Distance::pointToSegment`)."""
    ux, uy = bx - ax, by - ay
    len2 = ux * ux + uy * uy
    dax, day = px - ax, py - ay
    if len2 == 0.0:
        return np.sqrt(dax * dax + day * day)
    r = (dax * ux + day * uy) / len2
    if r <= 0.0:
        return np.sqrt(dax * dax + day * day)
    if r >= 1.0:
        return np.sqrt((px - bx) * (px - bx) + (py - by) * (py - by))
    return np.abs((-day) * ux - (-dax) * uy) / len2 * np.sqrt(len2)


@njit(cache=True)
def _edge_slabs(edges, lane, bounds, n_lanes):
    """Per lane, its y range cut into as many slabs as it has edges; each edge listed in every slab its y
    range meets (so a slab lists every edge whose y range holds a point of the slab)."""
    n_edges = edges.shape[0]
    per_lane = np.zeros(n_lanes, dtype=np.int64)
    for e in range(n_edges):
        per_lane[lane[e]] += 1
    slab_n = np.maximum(per_lane, 1)
    slab_first = np.zeros(n_lanes + 1, dtype=np.int64)
    for j in range(n_lanes):
        slab_first[j + 1] = slab_first[j] + slab_n[j]
    slab_y0 = np.zeros(n_lanes)
    slab_h = np.zeros(n_lanes)
    for j in range(n_lanes):
        if per_lane[j] > 0:
            slab_y0[j] = bounds[j, 1]
            slab_h[j] = (bounds[j, 3] - bounds[j, 1]) / slab_n[j]
    lo = np.empty(n_edges, dtype=np.int64)
    hi = np.empty(n_edges, dtype=np.int64)
    counts = np.zeros(slab_first[n_lanes] + 1, dtype=np.int64)
    for e in range(n_edges):
        j = lane[e]
        lo[e] = _slab(min(edges[e, 1], edges[e, 3]), slab_y0[j], slab_h[j], slab_n[j])
        hi[e] = _slab(max(edges[e, 1], edges[e, 3]), slab_y0[j], slab_h[j], slab_n[j])
        for s in range(lo[e], hi[e] + 1):
            counts[slab_first[j] + s + 1] += 1
    slab_start = np.cumsum(counts)
    fill = slab_start[:-1].copy()
    slab_edges = np.empty(slab_start[-1], dtype=np.int64)
    for e in range(n_edges):
        j = lane[e]
        for s in range(lo[e], hi[e] + 1):
            g = slab_first[j] + s
            slab_edges[fill[g]] = e
            fill[g] += 1
    return slab_first, slab_y0, slab_h, slab_n, slab_start, slab_edges


@njit(cache=True, inline="always")
def _slab(y, y0, h, n):
    """The slab of y (clipped to the n slabs; monotone in y)."""
    if h <= 0.0:
        return 0
    s = np.floor((y - y0) / h)
    return int(min(max(s, 0.0), n - 1.0))


@njit(cache=True, inline="always")
def _orientation_filter(ax, ay, bx, by, cx, cy):
    """GEOS' `orientationIndexFilter`: the sign of the orientation of c against a -> b where double
    arithmetic decides it (1 left, -1 right, 0 collinear), else 2."""
    detleft = (ax - cx) * (by - cy)
    detright = (ay - cy) * (bx - cx)
    det = detleft - detright
    if detleft > 0.0:
        if detright <= 0.0:
            return _sign(det)
        detsum = detleft + detright
    elif detleft < 0.0:
        if detright >= 0.0:
            return _sign(det)
        detsum = -detleft - detright
    else:
        return _sign(det)
    errbound = 1e-15 * detsum
    if det >= errbound or -det >= errbound:
        return _sign(det)
    return 2


@njit(cache=True, inline="always")
def _sign(v):
    return 1 if v > 0.0 else (-1 if v < 0.0 else 0)


@njit(cache=True)
def _interior(x, y, lanes, start, idx, edges, slab_first, slab_y0, slab_h, slab_n, slab_start, slab_edges):
    """`_EdgeIndex.interior`."""
    out = np.empty(idx.shape[0], dtype=np.int8)
    for c in range(lanes.shape[0]):
        j = lanes[c]
        for w in range(start[c], start[c + 1]):
            out[w] = _in_area(x[idx[w]], y[idx[w]], j, edges, slab_first, slab_y0, slab_h, slab_n, slab_start,
                              slab_edges)
    return out


@njit(cache=True, inline="always")
def _in_area(px, py, j, edges, slab_first, slab_y0, slab_h, slab_n, slab_start, slab_edges):
    """1 if p is in the interior of lane j, 0 on its boundary or outside, -1 undecided: GEOS'
    `RayCrossingCounter` over the edges of p's slab."""
    g = slab_first[j] + _slab(py, slab_y0[j], slab_h[j], slab_n[j])
    crossings, boundary, unsure = 0, False, False
    for m in range(slab_start[g], slab_start[g + 1]):
        e = slab_edges[m]
        x1, y1, x2, y2 = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
        if x1 < px and x2 < px:
            continue
        if px == x2 and py == y2:
            boundary = True
            continue
        if y1 == py and y2 == py:
            if min(x1, x2) <= px <= max(x1, x2):
                boundary = True
            continue
        if (y1 > py and y2 <= py) or (y2 > py and y1 <= py):
            orient = _orientation_filter(x1, y1, x2, y2, px, py)
            if orient == 2:
                unsure = True
            elif orient == 0:
                boundary = True
            elif (orient if y2 >= y1 else -orient) == 1:
                crossings += 1
    return 0 if boundary else (-1 if unsure else crossings % 2)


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
    on_road, multiple, oncoming, inter = _box_flags(
        np.ascontiguousarray(sub.reshape(k * t, 5, sub.shape[1])), np.ascontiguousarray(geom.neighbourhood[near] > 0),
        route.direction_mask[near], geom.intersection_mask[near])
    on_road, multiple, oncoming, inter = (a.reshape((k, t) + a.shape[1:]) for a in (on_road, multiple, oncoming, inter))
    off = ~on_road
    if drivable_tolerance_m > 0 and off.any():
        idx = np.nonzero(off)
        off[idx] = ~geom.near_any_lane(corners_xy_m[idx], drivable_tolerance_m)
    non_drivable = off.any(-1)
    oncoming &= bool(route.direction_ids)
    return AreaFlags(non_drivable, multiple, oncoming, inter)


@njit(cache=True)
def _box_flags(member, hood, direction, intersection):
    """Per box (B boxes; `member` (B, 5, L'): its 4 corners and centre in each near lane): which corners
    are on the road, MULTIPLE_LANES (no lane whose neighbourhood `hood` (L', n_lanes) holds every on-road
    corner), ONCOMING (the centre in no route-direction lane) and IN_INTERSECTION."""
    n_box, n_near, n_lanes = member.shape[0], member.shape[2], hood.shape[1]
    on_road = np.zeros((n_box, 4), dtype=np.bool_)
    multiple = np.zeros(n_box, dtype=np.bool_)
    oncoming = np.ones(n_box, dtype=np.bool_)
    inter = np.zeros(n_box, dtype=np.bool_)
    holding = np.empty((4, max(n_near, 1)), dtype=np.int64)      # the near lanes holding each corner
    count = np.zeros(4, dtype=np.int64)
    for b in range(n_box):
        first = -1
        for i in range(4):
            count[i] = 0
            for j in range(n_near):
                if member[b, i, j]:
                    holding[i, count[i]] = j
                    count[i] += 1
            on_road[b, i] = count[i] > 0
            if on_road[b, i] and first < 0:
                first = i
        if first >= 0:
            # a lane that holds every on-road corner in its neighbourhood neighbours the first one's lanes
            held = False
            for m in range(count[first]):
                for c in range(n_lanes):
                    if not hood[holding[first, m], c]:
                        continue
                    every = True
                    for i in range(4):
                        if count[i] == 0:
                            continue
                        found = False
                        for q in range(count[i]):
                            if hood[holding[i, q], c]:
                                found = True
                                break
                        if not found:
                            every = False
                            break
                    if every:
                        held = True
                        break
                if held:
                    break
            multiple[b] = not held
        for j in range(n_near):
            if member[b, 4, j]:
                if direction[j]:
                    oncoming[b] = False
                if intersection[j]:
                    inter[b] = True
    return on_road, multiple, oncoming, inter
