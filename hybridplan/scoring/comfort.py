"""Comfort series for K trajectories at once, with the definitions of `solvers.comfort`.

`solvers.comfort.comfort_series` handles one trajectory; scoring needs K of them per scene, so
this applies the same Savitzky-Golay filters (windows and orders imported from there, matrices
built by `scipy.signal.savgol_filter` on the identity) along axis 1 of (K, N) arrays. A test
checks that both give the same numbers.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import savgol_filter

from solvers.comfort import (ACCEL_ORDER, ACCEL_WINDOW, JERK_ORDER, JERK_WINDOW, YAW_ACCEL_ORDER, YAW_ACCEL_WINDOW,
                             YAW_RATE_ORDER, YAW_RATE_WINDOW)

from hybridplan.scene import HISTORY_TIMES_S, EgoState


@lru_cache(maxsize=64)
def _filter_matrix_t(n: int, window: int, order: int, deriv: int, dt_s: float) -> np.ndarray:
    """Transposed (n, n) filter matrix: ``series (K, n) @ M == savgol_filter(series, ..., axis=1)``."""
    window = min(window, n)
    m = savgol_filter(np.eye(n), window, order, deriv=deriv, delta=dt_s, axis=0).T
    m.setflags(write=False)
    return np.ascontiguousarray(m)


def comfort_series_batch(xy_m: np.ndarray, heading_rad: np.ndarray, dt_s: float) -> dict[str, np.ndarray]:
    """Per-sample comfort quantities of K trajectories (K, N, 2) / (K, N); each output is (K, N)."""
    n = xy_m.shape[1]
    vel = np.gradient(xy_m, dt_s, axis=1, edge_order=2)
    acc = np.gradient(vel, dt_s, axis=1, edge_order=2)
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    lon_raw = c * acc[..., 0] + s * acc[..., 1]
    lat_raw = -s * acc[..., 0] + c * acc[..., 1]
    smooth = _filter_matrix_t(n, ACCEL_WINDOW, ACCEL_ORDER, 0, dt_s)
    jerk = _filter_matrix_t(n, JERK_WINDOW, JERK_ORDER, 1, dt_s)
    lon = lon_raw @ smooth
    unwrapped = np.unwrap(heading_rad, axis=1)
    return {
        "lon_accel_mps2": lon,
        "lat_accel_mps2": lat_raw @ smooth,
        "jerk_mps3": (np.hypot(lon_raw, lat_raw) @ smooth) @ jerk,
        "lon_jerk_mps3": lon @ jerk,
        "yaw_rate_radps": unwrapped @ _filter_matrix_t(n, YAW_RATE_WINDOW, YAW_RATE_ORDER, 1, dt_s),
        "yaw_accel_radps2": unwrapped @ _filter_matrix_t(n, YAW_ACCEL_WINDOW, YAW_ACCEL_ORDER, 2, dt_s),
    }


def history_poses(ego: EgoState, dt_s: float, yaw_rate_t0_radps: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The 2 Hz ego history resampled at `dt_s` from -1.5 s up to (excluding) t0: (15, 2), (15,).

    Cubic splines through the recorded positions and headings, natural at -1.5 s and with the
    slopes the simulation starts from at t0 (recorded speed along the heading, the initial yaw
    rate), so history and simulation join without a kink. Positions only, not the recorded
    speeds, shape the interior: speeds and positions disagree in some files, and fitting both
    invents accelerations.
    """
    heading = np.unwrap(np.asarray(ego.history_heading_rad))
    v0 = float(ego.history_speed_mps[-1])
    end_velocity = v0 * np.array([np.cos(heading[-1]), np.sin(heading[-1])])
    values, slope = _history_spline_operator(float(dt_s))
    xy = values @ np.asarray(ego.history_xy_m, dtype=np.float64) + slope[:, None] * end_velocity[None]
    h = values @ heading + slope * yaw_rate_t0_radps
    return xy, h


@lru_cache(maxsize=8)
def _history_spline_operator(dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(values (Q, n), end slope (Q,)): the cubic spline through n samples at HISTORY_TIMES_S, natural
    at the start and with the given slope at t0, evaluated at the Q query times, as a linear map
    (the spline is linear in its data; built with `CubicSpline` on unit data)."""
    t = np.asarray(HISTORY_TIMES_S, dtype=np.float64)
    n = int(round((t[-1] - t[0]) / dt_s))
    tq = t[0] + dt_s * np.arange(n)
    values = CubicSpline(t, np.eye(len(t)), axis=0, bc_type=((2, np.zeros(len(t))), (1, np.zeros(len(t)))))(tq)
    slope = CubicSpline(t, np.zeros(len(t)), bc_type=((2, 0.0), (1, 1.0)))(tq)
    values.setflags(write=False)
    slope.setflags(write=False)
    return values, slope
