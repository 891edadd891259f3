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


def perturbed_plans(human_xyh: np.ndarray, rng, k: int = 20) -> np.ndarray:
    """The human future and k-1 variants: speed scaled, shifted sideways, rotated; many collide."""
    out = [human_xyh]
    for _ in range(k - 1):
        p = human_xyh.copy()
        p[:, :2] *= rng.uniform(0.3, 1.7)
        p[:, 1] += rng.uniform(-4.0, 4.0) * np.linspace(0.2, 1.0, 8)
        p[:, 2] += rng.normal(0.0, 0.05)
        out.append(p)
    return np.stack(out)
