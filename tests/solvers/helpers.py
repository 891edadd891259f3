"""Small trajectory builders for the solver tests."""

from __future__ import annotations

import numpy as np


def straight(speed_mps: float = 10.0, n: int = 8, dt_s: float = 0.5) -> np.ndarray:
    """Poses of constant-speed straight driving along x at dt_s, 2·dt_s, ..., n·dt_s."""
    t = np.arange(1, n + 1) * dt_s
    return np.column_stack([speed_mps * t, np.zeros(n), np.zeros(n)])


def circle(speed_mps: float, yaw_rate_radps: float, n: int = 8, dt_s: float = 0.5) -> np.ndarray:
    """Poses on a circle driven at constant speed and yaw rate, starting at the origin along x."""
    t = np.arange(1, n + 1) * dt_s
    radius = speed_mps / yaw_rate_radps
    heading = yaw_rate_radps * t
    return np.column_stack([radius * np.sin(heading), radius * (1.0 - np.cos(heading)), heading])
