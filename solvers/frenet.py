r"""The base trajectory the smoother's QP works around, its moving frame, and the composition.

Base: the unconstrained optimum of a cost like the smoother's (the weights `BaseFit` is given:
`SmootherConfig` w_ref, and w_acc, w_jerk × `base_smoothing`) over piecewise-jerk motions that
start in the initial state (p₀ = 0, v₀ along ψ₀, the measured longitudinal a₀), a fixed linear map
of the reference and (v₀, a₀), solved per axis in the start frame (x along ψ₀).

Frame at sample k: origin B_k, heading θ_k = ψ_ref,k + atan2(n_ref·B'_k, hypot(max(t_ref·B'_k,
0), v_floor)): the base's direction of travel well above v_floor, bending back to the reference
heading as the base comes to rest.

Composition of a QP solution (along-track δs, lateral d, with their rates) with the frame::

    p_k   = B_k + δs_k t_k + d_k n_k                                   (exact, linear)
    p'_k  = B'_k + (δṡ_k − θ̇_k d_k) t_k + (ḋ_k + θ̇_k δs_k) n_k
    ψ_k   = θ_k + atan2(ḋ_k + θ̇_k δs_k, hypot(max(t_k·p'_k, 0), v_floor))

with θ̇ the gradient of θ. At k = 0 the deviations and their rates are 0, so the output starts
exactly in the initial state (position, heading, velocity, longitudinal acceleration).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solvers.problem import LAT, LON
from solvers.trajectory import two_columns

__all__ = ["BaseFit", "Frame", "Composition"]


@dataclass(frozen=True)
class Frame:
    """The base trajectory and its frame at the K samples (start frame: x along ψ₀)."""

    xy: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    heading: np.ndarray
    """θ (unwrapped)."""
    cos: np.ndarray
    sin: np.ndarray
    rate: np.ndarray
    """θ̇ = gradient of θ."""
    rate2: np.ndarray
    """θ̈ = gradient of θ̇."""
    v_lon: np.ndarray
    """t·B': the base's speed along its frame."""
    v_lat: np.ndarray
    """n·B'."""
    acc_frame: np.ndarray
    """(K, 2) B'' in the frame's axes."""
    ref_dev: np.ndarray
    """(K, 2) the reference in the frame: (along, across) offsets of p_ref − B."""


@dataclass(frozen=True)
class Composition:
    """A QP solution put together with the frame: the trajectory it stands for."""

    xy: np.ndarray
    heading: np.ndarray
    v_lon: np.ndarray
    """t·p': speed along the frame."""
    v_lat: np.ndarray
    """n·p'."""
    accel_frame: np.ndarray
    """(K, 2) p'' in the frame's axes (along, across)."""
    heading_gain: np.ndarray
    """(W² + v_dev²)/W with W = hypot(max(v_lon, 0), v_floor), v_dev = ḋ + θ̇ δs: the lateral
    velocity change per radian of heading change at this point (the yaw rows' linearisation)."""

    def world(self, frame: "Frame", frame_vectors: np.ndarray) -> np.ndarray:
        """(K, 2) vectors given in the frame's axes, in the start frame."""
        c, s = frame.cos, frame.sin
        return two_columns(frame_vectors[:, 0] * c - frame_vectors[:, 1] * s,
                           frame_vectors[:, 0] * s + frame_vectors[:, 1] * c)


class BaseFit:
    """Fixed linear maps of the base fit (built once per grid and weights)."""

    def __init__(self, pos_map: np.ndarray, vel_map: np.ndarray, gradient: np.ndarray, dt_s: float, w_ref: float,
                 w_acc: float, w_jerk: float, speed_floor_mps: float):
        k = pos_map.shape[0]
        self._pos_map, self._vel_map, self._gradient = pos_map, vel_map, gradient
        self._t = np.arange(k) * dt_s
        self._floor = speed_floor_mps
        diff = np.diff(np.eye(k), axis=0) / dt_s
        hess = w_ref * pos_map.T @ pos_map + w_acc * np.eye(k) + w_jerk * diff.T @ diff
        # lateral: every acceleration free; longitudinal: a_0 = a0 fixed
        self._lat = np.linalg.solve(hess, w_ref * pos_map.T)
        free = np.linalg.solve(hess[1:, 1:], np.eye(k - 1))
        lon_ref = np.zeros((k, k))
        lon_ref[1:] = free @ (w_ref * pos_map.T[1:])
        self._lon_ref = lon_ref
        self._lon_v0 = -lon_ref @ self._t
        lon_a0 = np.zeros(k)
        lon_a0[0] = 1.0
        lon_a0[1:] = -free @ hess[1:, 0]
        self._lon_a0 = lon_a0

    def frame(self, ref_xy: np.ndarray, ref_heading: np.ndarray, speed_mps: float, accel_mps2: float) -> Frame:
        """The base and its frame for a reference (start frame) and the initial speed and
        longitudinal acceleration."""
        acc = two_columns(self._lon_ref @ ref_xy[:, 0] + self._lon_v0 * speed_mps + self._lon_a0 * accel_mps2,
                          self._lat @ ref_xy[:, 1])
        xy = self._pos_map @ acc
        xy[:, 0] += self._t * speed_mps
        vel = self._vel_map @ acc
        vel[:, 0] += speed_mps
        return self.frame_along(xy, vel, acc, ref_xy, ref_heading)

    def frame_along(self, xy: np.ndarray, vel: np.ndarray, acc: np.ndarray, ref_xy: np.ndarray,
                    ref_heading: np.ndarray) -> Frame:
        """The frame of any trajectory (positions, velocities, accelerations (K, 2), start frame)
        started in the initial state: the base's, or a solved pass's to work about it next."""
        cr, sr = np.cos(ref_heading), np.sin(ref_heading)
        along = cr * vel[:, 0] + sr * vel[:, 1]
        across = cr * vel[:, 1] - sr * vel[:, 0]
        heading = ref_heading + np.arctan2(across, np.hypot(np.maximum(along, 0.0), self._floor))
        c, s = np.cos(heading), np.sin(heading)
        rate = self._gradient @ heading
        dev = ref_xy - xy
        return Frame(xy=xy, vel=vel, acc=acc, heading=heading, cos=c, sin=s, rate=rate,
                     rate2=self._gradient @ rate, v_lon=c * vel[:, 0] + s * vel[:, 1],
                     v_lat=c * vel[:, 1] - s * vel[:, 0],
                     acc_frame=two_columns(c * acc[:, 0] + s * acc[:, 1], c * acc[:, 1] - s * acc[:, 0]),
                     ref_dev=two_columns(c * dev[:, 0] + s * dev[:, 1], c * dev[:, 1] - s * dev[:, 0]))

    def compose(self, frame: Frame, signals: np.ndarray | None) -> Composition:
        """The trajectory of `signals` ((2, 3, K) from `ComfortQP.signals`; None: all zero, the
        base itself) in `frame`."""
        if signals is None:
            floor = np.hypot(np.maximum(frame.v_lon, 0.0), self._floor)
            return Composition(xy=frame.xy, heading=frame.heading, v_lon=frame.v_lon, v_lat=frame.v_lat,
                               accel_frame=frame.acc_frame, heading_gain=floor)
        (ds, dsv, dsa), (d, dv, da) = signals
        c, s, w, w2 = frame.cos, frame.sin, frame.rate, frame.rate2
        v_lon = frame.v_lon + dsv - w * d
        v_dev = dv + w * ds
        floor = np.hypot(np.maximum(v_lon, 0.0), self._floor)
        accel = frame.acc_frame + two_columns(dsa - 2.0 * w * dv - w2 * d - w * w * ds,
                                              da + 2.0 * w * dsv + w2 * ds - w * w * d)
        return Composition(
            xy=frame.xy + two_columns(ds * c - d * s, ds * s + d * c),
            heading=frame.heading + np.arctan2(v_dev, floor),
            v_lon=v_lon,
            v_lat=frame.v_lat + v_dev,
            accel_frame=accel,
            heading_gain=floor + v_dev**2 / floor,
        )
