r"""Compiled (numba) arithmetic of one smoother call: the frame, the composition and the comfort check.

A smoother call is some two hundred numpy steps on 41-sample vectors, each a microsecond or two of
dispatch for a few hundred flops; here the same arithmetic runs as compiled loops:

* `base_frame` / `frame_along`: the base of `solvers.frenet.BaseFit` and its moving frame;
* `signals`, `compose`, `rotate`: a QP solution's signals and the trajectory they stand for in a
  frame, and frame vectors in the start frame; `row_bounds`, `row_excess`, `objective`: a pass's
  row bounds, how far a solution leaves them, and the QP's cost of a solution;
* `spline_reference`: the dense reference of `solvers.trajectory.dense_reference`;
* `comfort_check`: the HC metric's series (`solvers.comfort.series_from_raw` of
  `raw_body_accel`, history first) and its extremes, in and after the history.

The formulas are those of `solvers.frenet`, `solvers.problem`, `solvers.trajectory` and
`solvers.comfort` (whose docstrings state them); `tests/solvers/test_kernels.py` holds each kernel
equal to the numpy expressions. The metric's matrices are banded (Savitzky-Golay windows, the second
gradient), so `banded` keeps, per row, the columns between its first and last nonzero. numba caches
the machine code beside this file (`solvers.kernel_cache`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

from solvers.comfort import ABS_METRICS, comfort_operators

__all__ = ["BandedOperators", "banded", "metric_operators", "base_frame", "frame_along", "signals", "compose",
           "row_bounds", "row_excess", "objective", "rotate", "spline_reference", "comfort_check"]

METRICS = ("lon_accel_min_mps2", "lon_accel_max_mps2", *ABS_METRICS)
"""The order of the metric vectors `comfort_check` returns (the keys of `comfort_metrics`)."""


@dataclass(frozen=True)
class BandedOperators:
    """Matrices stacked (count, n, n) with each row's nonzero columns ``[band[i, r, 0], band[i, r, 1])``."""

    matrices: np.ndarray
    band: np.ndarray


def banded(*matrices: np.ndarray) -> BandedOperators:
    """The matrices (all (n, n)) stacked with their rows' nonzero column ranges."""
    stack = np.ascontiguousarray(np.stack(matrices), dtype=np.float64)
    nonzero = stack != 0.0
    n = stack.shape[2]
    first = np.argmax(nonzero, axis=2)
    last = n - np.argmax(nonzero[:, :, ::-1], axis=2)
    empty = ~nonzero.any(axis=2)
    first[empty], last[empty] = 0, 0
    return BandedOperators(stack, np.ascontiguousarray(np.stack([first, last], axis=2), dtype=np.int64))


@lru_cache(maxsize=32)
def metric_operators(n: int, dt_s: float) -> BandedOperators:
    """The HC metric's maps for n samples, in `comfort_check`'s order: second gradient, acceleration
    smoothing, jerk, yaw rate, yaw acceleration (`solvers.comfort.comfort_operators`)."""
    ops = comfort_operators(n, dt_s)
    return banded(ops.second, ops.accel_smooth, ops.jerk, ops.yaw_rate, ops.yaw_accel)


@njit(cache=True)
def _apply(matrix, band, x, out):
    """out = matrix @ x over each row's band."""
    for r in range(matrix.shape[0]):
        total = 0.0
        for c in range(band[r, 0], band[r, 1]):
            total += matrix[r, c] * x[c]
        out[r] = total


@njit(cache=True)
def spline_reference(position_map, heading_map, poses, speed_mps, heading_rad):
    """`solvers.trajectory.dense_reference` through the spline maps: the knots (0, 0) and the poses' xy
    (the initial slope the speed along `heading_rad`), and `heading_rad` then the poses' headings unwrapped
    by turns of at most π: (positions (N+1, 2), heading (N+1,))."""
    n = poses.shape[0]
    knots_x, knots_y, knots_heading = np.zeros(n + 1), np.zeros(n + 1), np.empty(n + 1)
    knots_heading[0] = heading_rad
    previous, turned = heading_rad, 0.0
    for i in range(n):
        knots_x[i + 1], knots_y[i + 1] = poses[i, 0], poses[i, 1]
        turned += (poses[i, 2] - previous + np.pi) % (2.0 * np.pi) - np.pi
        knots_heading[i + 1] = heading_rad + turned
        previous = poses[i, 2]
    slope_x, slope_y = speed_mps * np.cos(heading_rad), speed_mps * np.sin(heading_rad)
    k = position_map.shape[0]
    xy, heading = np.empty((k, 2)), np.empty(k)
    for r in range(k):
        x, y, h = position_map[r, n + 1] * slope_x, position_map[r, n + 1] * slope_y, 0.0
        for c in range(n + 1):
            x += position_map[r, c] * knots_x[c]
            y += position_map[r, c] * knots_y[c]
            h += heading_map[r, c] * knots_heading[c]
        xy[r, 0], xy[r, 1], heading[r] = x, y, h
    return xy, heading


@njit(cache=True)
def frame_along(xy, vel, acc, ref_xy, ref_heading, gradient, gradient_band, speed_floor_mps):
    """`solvers.frenet.BaseFit.frame_along`: (heading, cos, sin, rate, rate2, v_lon, v_lat,
    acc_frame, ref_dev) of the frame of a trajectory (positions, velocities, accelerations (K, 2))."""
    k = xy.shape[0]
    heading, cos, sin = np.empty(k), np.empty(k), np.empty(k)
    v_lon, v_lat = np.empty(k), np.empty(k)
    acc_frame, ref_dev = np.empty((k, 2)), np.empty((k, 2))
    for i in range(k):
        cr, sr = np.cos(ref_heading[i]), np.sin(ref_heading[i])
        along = cr * vel[i, 0] + sr * vel[i, 1]
        across = cr * vel[i, 1] - sr * vel[i, 0]
        heading[i] = ref_heading[i] + np.arctan2(across, np.hypot(max(along, 0.0), speed_floor_mps))
        c, s = np.cos(heading[i]), np.sin(heading[i])
        cos[i], sin[i] = c, s
        v_lon[i] = c * vel[i, 0] + s * vel[i, 1]
        v_lat[i] = c * vel[i, 1] - s * vel[i, 0]
        acc_frame[i, 0] = c * acc[i, 0] + s * acc[i, 1]
        acc_frame[i, 1] = c * acc[i, 1] - s * acc[i, 0]
        dx, dy = ref_xy[i, 0] - xy[i, 0], ref_xy[i, 1] - xy[i, 1]
        ref_dev[i, 0] = c * dx + s * dy
        ref_dev[i, 1] = c * dy - s * dx
    rate, rate2 = np.empty(k), np.empty(k)
    _apply(gradient, gradient_band, heading, rate)
    _apply(gradient, gradient_band, rate, rate2)
    return heading, cos, sin, rate, rate2, v_lon, v_lat, acc_frame, ref_dev


@njit(cache=True)
def signals(accel, maps, maps_band):
    """`solvers.problem.ComfortQP.signals`: (2, 3, K) [block][pos, vel, acc][k] of the accelerations
    (K, 2), with `maps` the (position, velocity) integration maps."""
    k = accel.shape[0]
    out = np.empty((2, 3, k))
    column = np.empty(k)
    for block in range(2):
        a = np.ascontiguousarray(accel[:, block])
        for signal in range(2):
            _apply(maps[signal], maps_band[signal], a, column)
            out[block, signal] = column
        out[block, 2] = a
    return out


@njit(cache=True)
def base_frame(maps, maps_band, lon_v0, lon_a0, t, speed_mps, accel_mps2, ref_xy, ref_heading, gradient,
               gradient_band, speed_floor_mps):
    """`solvers.frenet.BaseFit.frame`: the base's accelerations ``maps[0] @ ref_x + lon_v0 v0 + lon_a0 a0``
    and ``maps[1] @ ref_y``, its positions and velocities ``maps[2]``, ``maps[3]`` of them (each (K, 2),
    the speed's own part added), then `frame_along` of them."""
    k = t.shape[0]
    acc, xy, vel = np.empty((k, 2)), np.empty((k, 2)), np.empty((k, 2))
    column = np.empty(k)
    _apply(maps[0], maps_band[0], np.ascontiguousarray(ref_xy[:, 0]), column)
    for i in range(k):
        acc[i, 0] = column[i] + lon_v0[i] * speed_mps + lon_a0[i] * accel_mps2
    _apply(maps[1], maps_band[1], np.ascontiguousarray(ref_xy[:, 1]), column)
    acc[:, 1] = column
    motion = signals(acc, maps[2:], maps_band[2:])
    for i in range(k):
        xy[i, 0], xy[i, 1] = motion[0, 0, i] + t[i] * speed_mps, motion[1, 0, i]
        vel[i, 0], vel[i, 1] = motion[0, 1, i] + speed_mps, motion[1, 1, i]
    return (xy, vel, acc) + frame_along(xy, vel, acc, ref_xy, ref_heading, gradient, gradient_band, speed_floor_mps)


@njit(cache=True)
def compose(signals, frame_xy, frame_heading, cos, sin, rate, rate2, v_lon0, v_lat0, acc_frame0, speed_floor_mps):
    """`solvers.frenet.BaseFit.compose` of the signals (2, 3, K) in the frame: (xy, heading, v_lon,
    v_lat, accel_frame, heading_gain)."""
    k = signals.shape[2]
    xy, heading = np.empty((k, 2)), np.empty(k)
    v_lon, v_lat, gain = np.empty(k), np.empty(k), np.empty(k)
    accel_frame = np.empty((k, 2))
    for i in range(k):
        ds, dsv, dsa = signals[0, 0, i], signals[0, 1, i], signals[0, 2, i]
        d, dv, da = signals[1, 0, i], signals[1, 1, i], signals[1, 2, i]
        c, s, w, w2 = cos[i], sin[i], rate[i], rate2[i]
        v_lon[i] = v_lon0[i] + dsv - w * d
        v_dev = dv + w * ds
        floor = np.hypot(max(v_lon[i], 0.0), speed_floor_mps)
        accel_frame[i, 0] = acc_frame0[i, 0] + (dsa - 2.0 * w * dv - w2 * d - w * w * ds)
        accel_frame[i, 1] = acc_frame0[i, 1] + (da + 2.0 * w * dsv + w2 * ds - w * w * d)
        xy[i, 0] = frame_xy[i, 0] + (ds * c - d * s)
        xy[i, 1] = frame_xy[i, 1] + (ds * s + d * c)
        heading[i] = frame_heading[i] + np.arctan2(v_dev, floor)
        v_lat[i] = v_lat0[i] + v_dev
        gain[i] = floor + v_dev ** 2 / floor
    return xy, heading, v_lon, v_lat, accel_frame, gain


@njit(cache=True)
def row_bounds(value, lo, hi, inv_nominal, rows, slip_start, slip, yaw_start, gain):
    """The bounds of a pass's rows on their change from the linearisation point: ``scale·(lo − value)
    + rows`` and ``scale·(hi − value) + rows``, with the side-slip rows from `slip_start` bounded
    at ``lo, hi × slip`` and the two adjacent K-row yaw groups from `yaw_start` scaled × `gain`."""
    m, k = value.shape[0], gain.shape[0]
    lower, upper = np.empty(m), np.empty(m)
    for r in range(m):
        scale, low, high = inv_nominal[r], lo[r], hi[r]
        if slip_start <= r < slip_start + slip.shape[0]:
            low, high = low * slip[r - slip_start], high * slip[r - slip_start]
        if yaw_start <= r < yaw_start + 2 * k:
            scale *= gain[(r - yaw_start) % k]
        lower[r] = scale * (low - value[r]) + rows[r]
        upper[r] = scale * (high - value[r]) + rows[r]
    return lower, upper


@njit(cache=True)
def row_excess(rows, lower, upper, soft):
    """How far each row's value lies outside its bounds (0 inside), and the largest over the hard and
    over the soft rows (0 where there are none)."""
    excess = np.empty(rows.shape[0])
    hard_max, soft_max = 0.0, 0.0
    for r in range(rows.shape[0]):
        excess[r] = max(rows[r] - upper[r], lower[r] - rows[r], 0.0)
        if soft[r]:
            soft_max = max(soft_max, excess[r])
        else:
            hard_max = max(hard_max, excess[r])
    return excess, hard_max, soft_max


@njit(cache=True)
def objective(signals, ref_m, accel_offset, weights, excess, w_ref, w_acc, w_jerk, dt_s):
    """`solvers.problem.ComfortQP.objective`: w_ref Σ (p − ref)² + w_acc Σ (a + c)² + w_jerk Σ (Δ(a + c)/Δt)²
    over both blocks, plus ½ Σ ρ·excess² of the rows."""
    k = signals.shape[2]
    total = 0.0
    for block in range(2):
        previous = 0.0
        for i in range(k):
            dev = signals[block, 0, i] - ref_m[i, block]
            acc = signals[block, 2, i] + accel_offset[i, block]
            total += w_ref * dev * dev + w_acc * acc * acc
            if i > 0:
                jerk = (acc - previous) / dt_s
                total += w_jerk * jerk * jerk
            previous = acc
    penalty = 0.0
    for r in range(weights.shape[0]):
        penalty += weights[r] * excess[r] * excess[r]
    return total + 0.5 * penalty


@njit(cache=True)
def rotate(cos, sin, vectors):
    """(K, 2) vectors given in axes at angles (cos, sin), in the start frame."""
    out = np.empty((vectors.shape[0], 2))
    for i in range(vectors.shape[0]):
        out[i, 0] = vectors[i, 0] * cos[i] - vectors[i, 1] * sin[i]
        out[i, 1] = vectors[i, 0] * sin[i] + vectors[i, 1] * cos[i]
    return out


@njit(cache=True)
def _extremes(series, start, out):
    """The metric vector (`METRICS` order) of the series' rows from `start` on; NaN propagates, as in
    np.min / np.max."""
    out[0], out[1] = np.inf, -np.inf
    for j in range(2, 7):
        out[j] = 0.0
    for r in range(start, series.shape[0]):
        lon = series[r, 0]
        if np.isnan(lon) or np.isnan(out[0]):
            out[0], out[1] = np.nan, np.nan
        else:
            out[0], out[1] = min(out[0], lon), max(out[1], lon)
        for j in range(1, 6):
            value = abs(series[r, j])
            if np.isnan(value) or np.isnan(out[j + 1]):
                out[j + 1] = np.nan
            else:
                out[j + 1] = max(out[j + 1], value)


@njit(cache=True)
def comfort_check(operators, band, history_xyh, xy, heading):
    """The HC series of the trajectory (K, 2) and unwrapped heading (K,), with the (H, 3) history
    (H may be 0) first, its headings moved by the whole turns that meet the trajectory's first:
    ((H + K, 7) `series_from_raw` columns, the metric vector of all rows, of the rows from t0)."""
    h, k = history_xyh.shape[0], xy.shape[0]
    n = h + k
    x, y, psi = np.empty(n), np.empty(n), np.empty(n)
    turns = 0.0
    if h > 0:
        turns = 2.0 * np.pi * np.round((heading[0] - history_xyh[h - 1, 2]) / (2.0 * np.pi))
    for i in range(h):
        x[i], y[i], psi[i] = history_xyh[i, 0], history_xyh[i, 1], history_xyh[i, 2] + turns
    for i in range(k):
        x[h + i], y[h + i], psi[h + i] = xy[i, 0], xy[i, 1], heading[i]
    ax, ay = np.empty(n), np.empty(n)
    _apply(operators[0], band[0], x, ax)
    _apply(operators[0], band[0], y, ay)
    raw = np.empty((3, n))
    for i in range(n):
        c, s = np.cos(psi[i]), np.sin(psi[i])
        lon, lat = c * ax[i] + s * ay[i], c * ay[i] - s * ax[i]
        raw[0, i], raw[1, i], raw[2, i] = lon, lat, np.hypot(lon, lat)
    smooth = np.empty((3, n))
    for j in range(3):
        _apply(operators[1], band[1], raw[j], smooth[j])
    series = np.empty((n, 7))
    column = np.empty(n)
    for j, target in ((0, 3), (1, 6), (2, 2)):
        _apply(operators[2], band[2], smooth[j], column)
        series[:, target] = column
    series[:, 0], series[:, 1] = smooth[0], smooth[1]
    _apply(operators[3], band[3], psi, column)
    series[:, 4] = column
    _apply(operators[4], band[4], psi, column)
    series[:, 5] = column
    everywhere, future = np.empty(7), np.empty(7)
    _extremes(series, 0, everywhere)
    _extremes(series, h, future)
    return series, everywhere, future
