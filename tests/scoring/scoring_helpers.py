"""Plan builders shared by the scoring tests."""

import numpy as np


def constant_speed_plan(speed_mps: float, y_m: float = 0.0) -> np.ndarray:
    t = np.arange(1, 9) * 0.5
    return np.column_stack([speed_mps * t, np.full(8, y_m), np.zeros(8)])


def braking_plan(speed_mps: float, decel_mps2: float) -> np.ndarray:
    t = np.arange(1, 9) * 0.5
    t_stop = speed_mps / decel_mps2
    tt = np.minimum(t, t_stop)
    return np.column_stack([speed_mps * tt - 0.5 * decel_mps2 * tt ** 2, np.zeros(8), np.zeros(8)])
