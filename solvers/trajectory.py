"""Shared trajectory pieces: the ego state at t0, input checks and the dense reference.

A trajectory is (M, 3) poses (x_m, y_m, heading_rad) in the ego frame at t0 (origin at the ego,
x forward) at times dt_in, 2·dt_in, ..., horizon; the start (0, 0, heading0) is implied.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from solvers.kernels import spline_reference

__all__ = ["InitialState", "check_poses", "dense_reference", "wrap_angle"]


@dataclass(frozen=True)
class InitialState:
    """Ego state at t0 in the ego frame: the trajectory starts at (0, 0) with this motion."""

    speed_mps: float
    accel_mps2: float
    """Longitudinal acceleration along `heading_rad`."""
    heading_rad: float = 0.0
    history_xyh: np.ndarray | None = field(default=None, compare=False, repr=False)
    """Optional (H, 3) poses (x_m, y_m, heading_rad) at −H·Δt, ..., −Δt before t0 on the
    smoother's grid Δt, same frame: the past the EPDMS HC metric prepends to a plan, so the
    smoother's comfort check sees what the scorer sees."""

    def __post_init__(self):
        for name in ("speed_mps", "accel_mps2", "heading_rad"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"InitialState.{name}: must be finite, got {value!r}")
        if self.speed_mps < 0:
            raise ValueError(f"InitialState.speed_mps: must be >= 0, got {self.speed_mps!r}")
        if self.history_xyh is not None:
            history = np.array(self.history_xyh, dtype=np.float64)
            if history.ndim != 2 or history.shape[1] != 3 or len(history) < 1:
                raise ValueError(f"InitialState.history_xyh: expected shape (H, 3) with H >= 1, got {history.shape}")
            if not np.all(np.isfinite(history)):
                raise ValueError("InitialState.history_xyh: contains NaN or infinite values")
            history.setflags(write=False)
            object.__setattr__(self, "history_xyh", history)


def wrap_angle(angle_rad):
    """Angles wrapped to [-pi, pi). Twin of `hybridplan.scene.wrap_angle` (tests/test_twins.py): `solvers`
    imports nothing from `hybridplan`, and the scene types do not import the solver stage."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def two_columns(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 2) array of the columns a and b: `np.column_stack` of two vectors, at a third of its cost
    (the smoother builds a dozen such arrays per call)."""
    out = np.empty((len(a), 2))
    out[:, 0] = a
    out[:, 1] = b
    return out


def check_poses(xyh, dt_s: float | None, horizon_s: float, grid_dt_s: float) -> tuple[np.ndarray, int]:
    """Validate (M, 3) poses covering `horizon_s` at `dt_s` (default horizon / M), a whole
    multiple of `grid_dt_s`. Returns the poses as float array and that multiple."""
    poses = np.asarray(xyh, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) < 2:
        raise ValueError(f"xyh: expected shape (M, 3) with M >= 2, got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError("xyh: contains NaN or infinite values")
    dt_in = horizon_s / len(poses) if dt_s is None else float(dt_s)
    step = dt_in / grid_dt_s
    if abs(step - round(step)) > 1e-9 or round(step) < 1:
        raise ValueError(f"dt_s: must be a whole multiple of the grid step {grid_dt_s}, got {dt_in}")
    step = int(round(step))
    if abs(step * len(poses) * grid_dt_s - horizon_s) > 1e-9:
        raise ValueError(f"xyh: {len(poses)} poses at {dt_in} s do not cover the {horizon_s} s horizon")
    return poses, step


@lru_cache(maxsize=16)
def _spline_operators(n_knots: int, knot_step: int, steps: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear maps from knot data to the dense grid, built once: positions from (knot values,
    initial slope) as a (steps+1, n_knots+1) matrix, headings from knot values (steps+1, n_knots).
    With knot_step 1 the knots are the grid: the maps pick them as they are."""
    if knot_step == 1:
        pos, head = np.eye(steps + 1, n_knots + 1), np.eye(steps + 1, n_knots)
        pos.setflags(write=False)
        head.setflags(write=False)
        return pos, head
    from scipy.interpolate import CubicSpline  # here: scipy.interpolate takes half a second to import

    t_knots = np.arange(n_knots) * knot_step * dt_s
    t_dense = np.arange(steps + 1) * dt_s
    pos = np.empty((steps + 1, n_knots + 1))
    head = np.empty((steps + 1, n_knots))
    for j in range(n_knots):
        unit = np.zeros(n_knots)
        unit[j] = 1.0
        pos[:, j] = CubicSpline(t_knots, unit, bc_type=((1, 0.0), "not-a-knot"))(t_dense)
        head[:, j] = CubicSpline(t_knots, unit, bc_type="not-a-knot")(t_dense)
    pos[:, n_knots] = CubicSpline(t_knots, np.zeros(n_knots), bc_type=((1, 1.0), "not-a-knot"))(t_dense)
    pos.setflags(write=False)
    head.setflags(write=False)
    return pos, head


def dense_reference(poses: np.ndarray, step: int, ego: InitialState, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference on the grid t = 0, dt_s, ..., horizon: positions (N+1, 2) from a cubic spline in
    time through (0, 0) and the poses (initial slope = ego velocity, not-a-knot at the end), and
    the unwrapped heading (N+1,) from a not-a-knot cubic spline through heading0 and the poses'.
    With step 1 the poses are the grid already and are used as they are. The splines are fixed linear
    maps of the knots (`_spline_operators`), applied by `solvers.kernels.spline_reference`."""
    n = len(poses)
    return spline_reference(*_spline_operators(n + 1, step, step * n, dt_s), np.ascontiguousarray(poses),
                            ego.speed_mps, ego.heading_rad)
