"""Comfort quantities of a dense trajectory and the EPDMS history-comfort (HC) bounds.

NAVSIM's HC metric differentiates the ego states with Savitzky-Golay filters
(`scipy.signal.savgol_filter`, default ``mode="interp"``, window clipped to the series length):

* acceleration, body frame: window 8, order 2 (smoothing, no derivative);
* jerk: first derivative of that filtered acceleration, window 15, order 2 (longitudinal jerk
  from the longitudinal acceleration, jerk magnitude from the acceleration magnitude);
* yaw rate: first derivative of the unwrapped heading, window 5, order 2;
* yaw acceleration: second derivative of the unwrapped heading, window 5, order 3.

Here the states are (x, y, heading) poses only, so the raw acceleration comes from positions:
velocity ``v = np.gradient(xy, dt, edge_order=2)`` and acceleration ``a = np.gradient(v, dt,
edge_order=2)`` (world frame, exact for constant-acceleration motion, also at the ends),
projected on the body axes of each pose's heading, ``a_lon = a·(cos ψ, sin ψ)`` and
``a_lat = a·(-sin ψ, cos ψ)``, then filtered as above. Every step is linear in the positions,
so the filters are applied as cached matrices built by `savgol_filter` itself (same numbers,
about 20x faster on 41 samples than calling the filter each time).

HC is met when every value is strictly inside its bound. The scorer prepends the ego history
before calling `comfort_metrics`; the smoother checks its own 41 states.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from functools import lru_cache
from typing import Mapping

import numpy as np

__all__ = [
    "ComfortBounds",
    "ComfortOperators",
    "comfort_operators",
    "comfort_series",
    "comfort_metrics",
    "comfort_violations",
    "metrics_of_series",
    "raw_body_accel",
    "series_from_raw",
    "SERIES",
    "within_comfort",
]

ACCEL_WINDOW, ACCEL_ORDER = 8, 2
JERK_WINDOW, JERK_ORDER = 15, 2
YAW_RATE_WINDOW, YAW_RATE_ORDER = 5, 2
YAW_ACCEL_WINDOW, YAW_ACCEL_ORDER = 5, 3
MIN_SAMPLES = YAW_ACCEL_ORDER + 1
"""Fewest samples for which every filter is defined (window clipped to the length > order)."""
SERIES = ("lon_accel_mps2", "lat_accel_mps2", "jerk_mps3", "lon_jerk_mps3", "yaw_rate_radps", "yaw_accel_radps2")
"""The keys of `comfort_series`, the columns of `series_from_raw`'s array."""
ABS_METRICS = SERIES[1:]
"""The metrics bounded in absolute value (the longitudinal acceleration has a min and a max)."""


@dataclass(frozen=True)
class ComfortBounds:
    """EPDMS HC bounds (NAVSIM v2 defaults). Values must stay strictly inside.

    The defaults are the project's one definition of these numbers: the scoring config
    (`hybridplan.scoring.config.HistoryComfortConfig`) takes its defaults from here, and the
    planner hands the smoother the bounds of the scoring config it ranks with."""

    lon_accel_min_mps2: float = -4.05
    lon_accel_max_mps2: float = 2.40
    lat_accel_mps2: float = 4.89
    jerk_mps3: float = 8.37
    lon_jerk_mps3: float = 4.13
    yaw_rate_radps: float = 0.95
    yaw_accel_radps2: float = 1.93

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value) or (value <= 0) != (f.name == "lon_accel_min_mps2"):
                sign = "< 0" if f.name == "lon_accel_min_mps2" else "> 0"
                raise ValueError(f"ComfortBounds.{f.name}: must be finite and {sign}, got {value!r}")

    def scaled(self, factor: float) -> "ComfortBounds":
        """Every bound multiplied by `factor` in (0, 1]: the margin a planner keeps."""
        if not 0.0 < factor <= 1.0:
            raise ValueError(f"factor: must be in (0, 1], got {factor!r}")
        return replace(self, **{f.name: getattr(self, f.name) * factor for f in fields(self)})


@dataclass(frozen=True)
class ComfortOperators:
    """The metric's linear maps for series of n samples: ``M @ x`` equals the scipy call."""

    gradient: np.ndarray
    """``np.gradient(·, dt, edge_order=2)``."""
    second: np.ndarray
    """``gradient @ gradient``: the raw acceleration of positions."""
    accel_smooth: np.ndarray
    """``savgol_filter(·, 8, 2)`` (window clipped to n)."""
    jerk: np.ndarray
    """``savgol_filter(·, 15, 2, deriv=1, delta=dt)``."""
    jerk_of_raw: np.ndarray
    """``jerk @ accel_smooth``: the jerk of a raw acceleration series."""
    yaw_rate: np.ndarray
    """``savgol_filter(·, 5, 2, deriv=1, delta=dt)``."""
    yaw_accel: np.ndarray
    """``savgol_filter(·, 5, 3, deriv=2, delta=dt)``."""


def _savgol_matrix(n: int, window: int, order: int, deriv: int, dt_s: float) -> np.ndarray:
    from scipy.signal import savgol_filter  # here: scipy.signal takes a second to import

    matrix = savgol_filter(np.eye(n), min(window, n), order, deriv=deriv, delta=dt_s, axis=0)
    matrix.setflags(write=False)
    return matrix


@lru_cache(maxsize=32)
def comfort_operators(n: int, dt_s: float) -> ComfortOperators:
    """The (n, n) matrices of the comfort metric, built once per (n, dt_s) with `savgol_filter`."""
    if n < MIN_SAMPLES:
        raise ValueError(f"n: need at least {MIN_SAMPLES} samples, got {n}")
    gradient = np.gradient(np.eye(n), dt_s, axis=0, edge_order=2)
    smooth = _savgol_matrix(n, ACCEL_WINDOW, ACCEL_ORDER, 0, dt_s)
    jerk = _savgol_matrix(n, JERK_WINDOW, JERK_ORDER, 1, dt_s)
    second, jerk_of_raw = gradient @ gradient, jerk @ smooth
    for matrix in (gradient, second, jerk_of_raw):
        matrix.setflags(write=False)
    return ComfortOperators(
        gradient=gradient,
        second=second,
        accel_smooth=smooth,
        jerk=jerk,
        jerk_of_raw=jerk_of_raw,
        yaw_rate=_savgol_matrix(n, YAW_RATE_WINDOW, YAW_RATE_ORDER, 1, dt_s),
        yaw_accel=_savgol_matrix(n, YAW_ACCEL_WINDOW, YAW_ACCEL_ORDER, 2, dt_s),
    )


def _check_inputs(xy_m, heading_rad, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    xy = np.asarray(xy_m, dtype=np.float64)
    heading = np.asarray(heading_rad, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy_m: expected shape (N, 2), got {xy.shape}")
    if heading.shape != (len(xy),):
        raise ValueError(f"heading_rad: expected shape ({len(xy)},), got {heading.shape}")
    if len(xy) < MIN_SAMPLES:
        raise ValueError(f"xy_m: need at least {MIN_SAMPLES} samples, got {len(xy)}")
    if not (np.all(np.isfinite(xy)) and np.all(np.isfinite(heading))):
        raise ValueError("xy_m, heading_rad: contain NaN or infinite values")
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s: must be finite and > 0, got {dt_s!r}")
    return xy, heading


def comfort_series(xy_m: np.ndarray, heading_rad: np.ndarray, dt_s: float) -> dict[str, np.ndarray]:
    """Per-sample comfort quantities of poses sampled every `dt_s` seconds.

    Returns arrays of length N: ``lon_accel_mps2``, ``lat_accel_mps2``, ``jerk_mps3`` (time
    derivative of the acceleration magnitude), ``lon_jerk_mps3``, ``yaw_rate_radps``,
    ``yaw_accel_radps2``.
    """
    xy, heading = _check_inputs(xy_m, heading_rad, dt_s)
    ops = comfort_operators(len(xy), float(dt_s))
    series = series_from_raw(ops, *raw_body_accel(ops, xy, heading), np.unwrap(heading))
    return {name: series[:, i].copy() for i, name in enumerate(SERIES)}


def raw_body_accel(ops: ComfortOperators, xy_m: np.ndarray, heading_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unfiltered (longitudinal, lateral) acceleration the metric starts from: the
    positions' second gradient projected on each pose's heading axes. No input checks."""
    accel_xy = ops.second @ xy_m
    cos_h, sin_h = np.cos(heading_rad), np.sin(heading_rad)
    return (cos_h * accel_xy[:, 0] + sin_h * accel_xy[:, 1],
            cos_h * accel_xy[:, 1] - sin_h * accel_xy[:, 0])


def series_from_raw(ops: ComfortOperators, lon_raw: np.ndarray, lat_raw: np.ndarray,
                    unwrapped_heading_rad: np.ndarray) -> np.ndarray:
    """`comfort_series` from the raw body accelerations and the unwrapped heading (no checks),
    as one (N, 7) array: the columns of `SERIES`, then the jerk filter of the lateral
    acceleration (not a metric; the smoother bounds it)."""
    raw = np.empty((len(lon_raw), 3))
    raw[:, 0], raw[:, 1] = lon_raw, lat_raw
    raw[:, 2] = np.hypot(lon_raw, lat_raw)
    out = np.empty((len(lon_raw), 7))
    out[:, :3] = ops.accel_smooth @ raw
    jerk = ops.jerk @ out[:, :3]
    out[:, 3], out[:, 6], out[:, 2] = jerk[:, 0], jerk[:, 1], jerk[:, 2]
    out[:, 4] = ops.yaw_rate @ unwrapped_heading_rad
    out[:, 5] = ops.yaw_accel @ unwrapped_heading_rad
    return out


def comfort_metrics(xy_m: np.ndarray, heading_rad: np.ndarray, dt_s: float) -> dict[str, float]:
    """Extreme value of each comfort quantity (see `comfort_series`), the numbers HC checks.

    Keys: ``lon_accel_min_mps2``, ``lon_accel_max_mps2`` and the largest absolute values
    ``lat_accel_mps2``, ``jerk_mps3``, ``lon_jerk_mps3``, ``yaw_rate_radps``, ``yaw_accel_radps2``.
    """
    xy, heading = _check_inputs(xy_m, heading_rad, dt_s)
    ops = comfort_operators(len(xy), float(dt_s))
    return metrics_of_series(series_from_raw(ops, *raw_body_accel(ops, xy, heading), np.unwrap(heading)))


def metrics_of_series(series: np.ndarray) -> dict[str, float]:
    """The extremes `comfort_metrics` reports, of a `series_from_raw` array."""
    lon = series[:, 0]
    extremes = np.abs(series[:, 1:6]).max(axis=0)
    return {"lon_accel_min_mps2": float(lon.min()), "lon_accel_max_mps2": float(lon.max()),
            **dict(zip(SERIES[1:], extremes.tolist()))}


def comfort_violations(metrics: Mapping[str, float], bounds: ComfortBounds = ComfortBounds()) -> list[str]:
    """Names of the metrics (keys of `comfort_metrics`) that are not strictly inside `bounds`."""
    bad = []
    if not metrics["lon_accel_min_mps2"] > bounds.lon_accel_min_mps2:
        bad.append("lon_accel_min_mps2")
    if not metrics["lon_accel_max_mps2"] < bounds.lon_accel_max_mps2:
        bad.append("lon_accel_max_mps2")
    for name in ABS_METRICS:
        if not metrics[name] < getattr(bounds, name):
            bad.append(name)
    return bad


def within_comfort(metrics: Mapping[str, float], bounds: ComfortBounds = ComfortBounds()) -> bool:
    """True when every metric is strictly inside `bounds` (the HC metric scores 1)."""
    return not comfort_violations(metrics, bounds)
