"""Plans of 8 poses → 41 simulated states at 0.1 s: interpolate, track with LQR, drive a bicycle.

Plans are box-centre poses in the ego frame at t0. The current ego state is prepended (t = 0),
the 9 poses are linearly interpolated to 0.1 s, converted to the rear axle, tracked, and the
simulated rear-axle states converted back to box centres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hybridplan.config import StrictModel
from hybridplan.scene import DT_S, HISTORY_TIMES_S, EgoState
from hybridplan.sim.bicycle import VehicleParams
from hybridplan.sim.tracker import BatchLQR, LQRParams

from pydantic import Field

N_STATES = 41
STEPS_PER_POSE = 5
"""0.5 s between plan poses at 0.1 s simulation steps."""


class LQRConfig(StrictModel):
    q_longitudinal: float = Field(10.0, gt=0)
    r_longitudinal: float = Field(1.0, gt=0)
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = Field(1.0, gt=0)
    horizon_steps: int = Field(10, ge=1, le=40)
    jerk_penalty: float = Field(1e-4, ge=0)
    curvature_rate_penalty: float = Field(1e-2, ge=0)
    stopping_speed_mps: float = Field(0.2, ge=0)
    stopping_gain: float = Field(0.5, gt=0)


class VehicleConfig(StrictModel):
    """Bicycle geometry as fractions of the ego box length (NAVSIM's Pacifica: 3.089 / 5.176 and
    1.461 / 5.176), so each recorded vehicle keeps its own size."""

    wheelbase_per_length: float = Field(0.597, gt=0, lt=1)
    rear_axle_to_center_per_length: float = Field(0.282, ge=0, lt=0.5)
    accel_time_constant_s: float = Field(0.2, ge=0)
    steering_time_constant_s: float = Field(0.05, ge=0)
    max_steering_rad: float = Field(np.pi / 3, gt=0, lt=np.pi / 2)


class SimConfig(StrictModel):
    dt_s: float = Field(DT_S, gt=0)
    tracker: Literal["lqr", "replay"] = "lqr"
    """`lqr`: the spec's tracker and bicycle; `replay`: the interpolated plan itself, untracked (a
    diagnostic that separates what the map says about the poses from what tracking adds)."""
    lqr: LQRConfig = Field(default_factory=LQRConfig)
    vehicle: VehicleConfig = Field(default_factory=VehicleConfig)

    def vehicle_params(self, length_m: float) -> VehicleParams:
        v = self.vehicle
        return VehicleParams(v.wheelbase_per_length * length_m, v.rear_axle_to_center_per_length * length_m,
                             v.accel_time_constant_s, v.steering_time_constant_s, v.max_steering_rad)

    def lqr_params(self) -> LQRParams:
        return LQRParams(**self.lqr.model_dump())


@dataclass(frozen=True)
class SimStart:
    """Ego box-centre state the simulation starts from (ego frame at t0): pose, speed, acceleration and
    yaw rate. Not `solvers.InitialState`, the smoother's t0 motion (speed, acceleration, past poses)."""

    xy_m: np.ndarray
    heading_rad: float
    speed_mps: float
    accel_mps2: float
    yaw_rate_radps: float = 0.0


def path_yaw_rate(ego: EgoState, index: int = -1, min_step_m: float = 0.5) -> float:
    """Yaw rate at history `index` as speed × curvature of the circle through the last three
    recorded positions (recorded headings are noisier than positions in several data sets);
    0 when the ego moved less than `min_step_m` between samples or fewer than 3 samples exist."""
    i = index % len(HISTORY_TIMES_S)
    if i < 2:
        return 0.0
    p0, p1, p2 = (np.asarray(ego.history_xy_m[j], dtype=np.float64) for j in (i - 2, i - 1, i))
    a, b, c = np.linalg.norm(p1 - p0), np.linalg.norm(p2 - p1), np.linalg.norm(p2 - p0)
    if min(a, b) < min_step_m:
        return 0.0
    cross = (p1[0] - p0[0]) * (p2[1] - p1[1]) - (p1[1] - p0[1]) * (p2[0] - p1[0])
    curvature = 2.0 * cross / (a * b * c)
    return float(ego.history_speed_mps[i] * curvature)


def sim_start_at(ego: EgoState, index: int = -1) -> SimStart:
    """The recorded ego state at history `index` (-1: t0, -2: t0 - 0.5 s), yaw rate from `path_yaw_rate`."""
    i = index % len(HISTORY_TIMES_S)
    return SimStart(np.array(ego.history_xy_m[i], dtype=np.float64), float(ego.history_heading_rad[i]),
                        float(ego.history_speed_mps[i]), float(ego.history_accel_mps2[i]), path_yaw_rate(ego, i))


@dataclass(frozen=True)
class SimulatedStates:
    """K simulated trajectories of 41 states at 0.1 s (t = 0 .. 4 s), box centre, ego frame.

    `reference_xy_m` / `reference_heading_rad` are the interpolated plans the tracker followed.
    """

    xy_m: np.ndarray
    heading_rad: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    steering_rad: np.ndarray
    yaw_rate_radps: np.ndarray
    reference_xy_m: np.ndarray = field(repr=False)
    reference_heading_rad: np.ndarray = field(repr=False)
    dt_s: float = DT_S

    def __len__(self) -> int:
        return self.xy_m.shape[0]

    def poses_xyh(self) -> np.ndarray:
        """(K, 41, 3) box-centre poses."""
        return np.concatenate([self.xy_m, self.heading_rad[..., None]], axis=-1)

    def subset(self, index) -> "SimulatedStates":
        return SimulatedStates(self.xy_m[index], self.heading_rad[index], self.speed_mps[index],
                               self.accel_mps2[index], self.steering_rad[index], self.yaw_rate_radps[index],
                               self.reference_xy_m[index], self.reference_heading_rad[index], self.dt_s)


def interpolate_plans(plans_xyh: np.ndarray, start: SimStart) -> tuple[np.ndarray, np.ndarray]:
    """(K, 8, 3) plans with the start pose prepended, linearly interpolated to (K, 41) at 0.1 s."""
    k = plans_xyh.shape[0]
    poses = np.concatenate([np.broadcast_to(np.r_[start.xy_m, start.heading_rad], (k, 1, 3)), plans_xyh], axis=1)
    heading = np.unwrap(poses[..., 2], axis=1)
    i = np.arange(N_STATES)
    lo = np.minimum(i // STEPS_PER_POSE, poses.shape[1] - 2)
    w = (i - lo * STEPS_PER_POSE) / STEPS_PER_POSE
    xy = poses[:, lo, :2] * (1 - w)[None, :, None] + poses[:, lo + 1, :2] * w[None, :, None]
    h = heading[:, lo] * (1 - w)[None] + heading[:, lo + 1] * w[None]
    return xy, h


def simulate_plans(plans_xyh: np.ndarray, start: SimStart, length_m: float,
                   config: SimConfig | None = None) -> SimulatedStates:
    """Track K plans (K, 8, 3) from `start`; non-finite plans must be replaced by the caller."""
    config = config or SimConfig()
    params = config.vehicle_params(length_m)
    dt = config.dt_s
    plans = np.asarray(plans_xyh, dtype=np.float64)
    if config.tracker == "replay":
        return replay_plans(plans, start, params.wheelbase_m, dt)
    k = plans.shape[0]
    ref_xy, ref_h = interpolate_plans(plans, start)
    lr = params.rear_axle_to_center_m
    cos_r, sin_r = np.cos(ref_h), np.sin(ref_h)
    ref_rear = ref_xy - lr * np.stack([cos_r, sin_r], axis=-1)
    lqr = BatchLQR(ref_rear, ref_h, dt, params.wheelbase_m, config.lqr_params())

    steer0 = 0.0
    if start.speed_mps > 0.5:
        steer0 = float(np.arctan(params.wheelbase_m * start.yaw_rate_radps / start.speed_mps))
    steer0 = float(np.clip(steer0, -params.max_steering_rad, params.max_steering_rad))
    c0, s0 = np.cos(start.heading_rad), np.sin(start.heading_rad)
    state0 = np.empty((6, k))
    state0[:] = np.array([start.xy_m[0] - lr * c0, start.xy_m[1] - lr * s0, start.heading_rad, start.speed_mps,
                          start.accel_mps2, steer0])[:, None]
    out = lqr.rollout(state0, params, N_STATES)       # (T, 6, K): BatchLQR.controls + bicycle.propagate
    out = out.transpose(1, 2, 0)
    heading = out[2]
    centre = np.stack([out[0] + lr * np.cos(heading), out[1] + lr * np.sin(heading)], axis=-1)
    yaw_rate = out[3] * np.tan(out[5]) / params.wheelbase_m
    return SimulatedStates(centre, heading, out[3], out[4], out[5], yaw_rate, ref_xy, ref_h, dt)


def replay_plans(plans_xyh: np.ndarray, start: SimStart, wheelbase_m: float, dt_s: float = DT_S) -> SimulatedStates:
    """The interpolated plans as states, untracked: speed and acceleration by finite differences of
    the positions, yaw rate of the headings, steering from the yaw rate."""
    ref_xy, ref_h = interpolate_plans(np.asarray(plans_xyh, dtype=np.float64), start)
    step = np.linalg.norm(np.diff(ref_xy, axis=1), axis=-1) / dt_s
    speed = np.concatenate([np.full((len(ref_xy), 1), start.speed_mps), step], axis=1)
    accel = np.concatenate([np.full((len(ref_xy), 1), start.accel_mps2), np.diff(speed, axis=1) / dt_s], axis=1)
    yaw_rate = np.concatenate([np.full((len(ref_xy), 1), start.yaw_rate_radps), np.diff(ref_h, axis=1) / dt_s], axis=1)
    steering = np.arctan(wheelbase_m * yaw_rate / np.maximum(speed, 0.5))
    return SimulatedStates(ref_xy.copy(), ref_h.copy(), speed, accel, steering, yaw_rate, ref_xy, ref_h, dt_s)
