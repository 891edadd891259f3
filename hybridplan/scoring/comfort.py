"""Comfort series for K trajectories at once: HC with the definitions of `solvers.comfort`, EC with NAVSIM's.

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
from hybridplan.scoring.config import ExtendedComfortConfig
from hybridplan.sim.simulate import SimulatedStates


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


EC_YAW_ACCEL_ORDER = 2
"""NAVSIM's extended comfort differentiates the heading twice with polynomial order 2 (its history
comfort uses 3)."""


def extended_comfort_series(accel_mps2: np.ndarray, heading_rad: np.ndarray, dt_s: float) -> dict[str, np.ndarray]:
    """NAVSIM's extended-comfort features of K state series (K, N), each (K, N): the acceleration
    magnitude of the states (the bicycle's lateral acceleration state is 0, so |a_lon|) smoothed,
    its jerk, and the yaw rate and yaw acceleration of the unwrapped heading; windows as HC's."""
    n = accel_mps2.shape[1]
    acc = np.abs(accel_mps2) @ _filter_matrix_t(n, ACCEL_WINDOW, ACCEL_ORDER, 0, dt_s)
    unwrapped = np.unwrap(heading_rad, axis=1)
    return {
        "accel_mps2": acc,
        "jerk_mps3": acc @ _filter_matrix_t(n, JERK_WINDOW, JERK_ORDER, 1, dt_s),
        "yaw_rate_radps": unwrapped @ _filter_matrix_t(n, YAW_RATE_WINDOW, YAW_RATE_ORDER, 1, dt_s),
        "yaw_accel_radps2": unwrapped @ _filter_matrix_t(n, YAW_ACCEL_WINDOW, EC_YAW_ACCEL_ORDER, 2, dt_s),
    }


def two_frame_comfort(current: SimulatedStates, previous: SimulatedStates, cfg: ExtendedComfortConfig) -> np.ndarray:
    """EC (K,) of K simulated runs against the previous plan's run (1 row), as NAVSIM's two-frame
    extended comfort: both runs are cut to the `overlap_states` of common absolute time first (this
    run's first, the previous run's last), the features are taken from the states on those cuts
    (`extended_comfort_series`), and each root-mean-square difference must stay within its bound."""
    n = cfg.overlap_states
    shift = previous.xy_m.shape[1] - n
    cur = extended_comfort_series(current.accel_mps2[:, :n], current.heading_rad[:, :n], current.dt_s)
    old = extended_comfort_series(previous.accel_mps2[:, shift:shift + n], previous.heading_rad[:, shift:shift + n],
                                  current.dt_s)
    ok = np.ones(len(current), dtype=bool)
    for name, bound in (("accel_mps2", cfg.accel_rms_mps2), ("jerk_mps3", cfg.jerk_rms_mps3),
                        ("yaw_rate_radps", cfg.yaw_rate_rms_radps), ("yaw_accel_radps2", cfg.yaw_accel_rms_radps2)):
        ok &= np.sqrt(np.mean((cur[name] - old[name]) ** 2, axis=1)) <= bound
    return ok.astype(np.float64)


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
