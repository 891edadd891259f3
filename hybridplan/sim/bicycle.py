"""Kinematic bicycle with first-order actuator lags, referenced at the rear axle, vectorised over candidates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VehicleParams:
    """Geometry and actuator dynamics of the simulated ego.

    `rear_axle_to_center_m` is the distance from the rear axle to the box centre (the project's
    reference point); plans are given at the box centre and tracked at the rear axle.
    """

    wheelbase_m: float
    rear_axle_to_center_m: float
    accel_time_constant_s: float = 0.2
    steering_time_constant_s: float = 0.05
    max_steering_rad: float = np.pi / 3


def propagate(x_m, y_m, heading_rad, speed_mps, accel_mps2, steering_rad, accel_cmd_mps2, steering_rate_cmd_radps,
              params: VehicleParams, dt_s: float):
    """One explicit Euler step of `dt_s` for rear-axle states (arrays of shape (K,)).

    The commanded acceleration and the steering angle the commanded rate would reach pass
    through first-order lags; position and heading integrate the current speed and steering,
    speed integrates the lagged acceleration (nuPlan's kinematic bicycle). Returns the new
    (x, y, heading, speed, accel, steering).
    """
    accel = accel_mps2 + (dt_s / (dt_s + params.accel_time_constant_s)) * (accel_cmd_mps2 - accel_mps2)
    steering = steering_rad + (dt_s * dt_s / (dt_s + params.steering_time_constant_s)) * steering_rate_cmd_radps
    step = speed_mps * dt_s
    return (x_m + step * np.cos(heading_rad), y_m + step * np.sin(heading_rad),
            heading_rad + step * np.tan(steering_rad) / params.wheelbase_m, speed_mps + accel * dt_s, accel,
            np.clip(steering, -params.max_steering_rad, params.max_steering_rad))
