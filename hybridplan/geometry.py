"""Plane geometry shared by the stages: oriented boxes and points located on polylines (numpy, numba).

`box_corners` is the one numpy home of box corners; the model keeps a torch twin for its losses
(`hybridplan.model.metrics.box_corners`), with the same corner order. `locate_on_polylines` is the one
point-to-polyline projection of the scorer (route and lane centerlines alike).
"""

from __future__ import annotations

import numpy as np
from numba import njit


def box_corners(xy_m: np.ndarray, heading_rad: np.ndarray, length_m, width_m) -> np.ndarray:
    """Corners (..., 4, 2) of boxes centred at `xy_m` (..., 2): front-left, front-right, rear-right, rear-left."""
    c, s = np.cos(heading_rad)[..., None], np.sin(heading_rad)[..., None]
    hl = np.asarray(length_m, dtype=np.float64)[..., None] / 2.0
    hw = np.asarray(width_m, dtype=np.float64)[..., None] / 2.0
    lon = hl * np.array([1.0, 1.0, -1.0, -1.0])
    lat = hw * np.array([1.0, -1.0, -1.0, 1.0])
    x = xy_m[..., 0:1] + c * lon - s * lat
    y = xy_m[..., 1:2] + s * lon + c * lat
    return np.stack([x, y], axis=-1)


def locate_on_polylines(line_xy_m: np.ndarray, first: np.ndarray, n_seg: np.ndarray, xy_m: np.ndarray,
                        which: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each point xy_m[i] (P, 2) lies on polyline `which[i]` of a flat table of polylines.

    Polyline w is the points `line_xy_m[first[w] : first[w] + n_seg[w] + 1]`. Returns, per point, the
    arclength along its polyline of the closest point, the distance to it, and the index into
    `line_xy_m` of the start of the closest segment (the first on ties). The numbers are GEOS' own
    (`shapely.line_locate_point` and `shapely.distance` on one polyline, tested equal).
    """
    pts = np.ascontiguousarray(np.asarray(xy_m, dtype=np.float64).reshape(-1, 2))
    return _locate(np.ascontiguousarray(line_xy_m, dtype=np.float64), np.ascontiguousarray(first, dtype=np.int64),
                   np.ascontiguousarray(n_seg, dtype=np.int64), pts, np.ascontiguousarray(which, dtype=np.int64))


@njit(cache=True)
def _locate(line, first, n_seg, pts, which):
    """`locate_on_polylines`: GEOS' definitions operation for operation: `Distance::pointToSegment` for
    the distance (a zero-length segment is its start point), the first segment of least distance, and
    the projection factor clipped to the segment for the arclength (`LengthIndexOfPoint`)."""
    n_pts = pts.shape[0]
    meas = np.empty(n_pts)
    dist = np.empty(n_pts)
    seg = np.empty(n_pts, dtype=np.int64)
    for i in range(n_pts):
        px, py = pts[i, 0], pts[i, 1]
        w = which[i]
        best, best_m, best_j, start = np.inf, 0.0, first[w], 0.0
        for j in range(first[w], first[w] + n_seg[w]):
            ax, ay, bx, by = line[j, 0], line[j, 1], line[j + 1, 0], line[j + 1, 1]
            ux, uy = bx - ax, by - ay
            len2 = ux * ux + uy * uy
            dax, day = px - ax, py - ay
            if len2 == 0.0:
                r = 0.0
                d = np.sqrt(dax * dax + day * day)
            else:
                r = (dax * ux + day * uy) / len2
                if r <= 0.0:
                    d = np.sqrt(dax * dax + day * day)
                elif r >= 1.0:
                    d = np.sqrt((px - bx) * (px - bx) + (py - by) * (py - by))
                else:
                    d = np.abs((-day) * ux - (-dax) * uy) / len2 * np.sqrt(len2)
            seg_len = np.sqrt(len2)
            if d < best:
                best = d
                best_j = j
                best_m = start if r <= 0.0 else (start + r * seg_len if r <= 1.0 else start + seg_len)
            start += seg_len
        meas[i] = best_m
        dist[i] = best
        seg[i] = best_j
    return meas, dist, seg
