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

from solvers import kernels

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
        return kernels.rotate(frame.cos, frame.sin, frame_vectors)


class BaseFit:
    """Fixed linear maps of the base fit (built once per grid and weights)."""

    def __init__(self, pos_map: np.ndarray, vel_map: np.ndarray, gradient: np.ndarray, dt_s: float, w_ref: float,
                 w_acc: float, w_jerk: float, speed_floor_mps: float):
        k = pos_map.shape[0]
        self._t = np.arange(k) * dt_s
        self._floor = speed_floor_mps
        diff = np.diff(np.eye(k), axis=0) / dt_s
        hess = w_ref * pos_map.T @ pos_map + w_acc * np.eye(k) + w_jerk * diff.T @ diff
        # lateral: every acceleration free; longitudinal: a_0 = a0 fixed
        lat = np.linalg.solve(hess, w_ref * pos_map.T)
        free = np.linalg.solve(hess[1:, 1:], np.eye(k - 1))
        lon_ref = np.zeros((k, k))
        lon_ref[1:] = free @ (w_ref * pos_map.T[1:])
        self._lon_v0 = -lon_ref @ self._t
        lon_a0 = np.zeros(k)
        lon_a0[0] = 1.0
        lon_a0[1:] = -free @ hess[1:, 0]
        self._lon_a0 = lon_a0
        maps = kernels.banded(lon_ref, lat, pos_map, vel_map)
        self._maps = (maps.matrices, maps.band)
        """acc = lon_ref @ ref_x + lon_v0·v0 + lon_a0·a0 and lat @ ref_y, positions and velocities
        pos_map, vel_map @ acc."""
        gradient = kernels.banded(gradient)
        self._gradient_band = (gradient.matrices[0], gradient.band[0])

    def frame(self, ref_xy: np.ndarray, ref_heading: np.ndarray, speed_mps: float, accel_mps2: float) -> Frame:
        """The base and its frame for a reference (start frame) and the initial speed and
        longitudinal acceleration: per axis ``acc = lon_ref @ ref_x + lon_v0 v0 + lon_a0 a0`` and
        ``lat @ ref_y``, integrated (`solvers.kernels.base_frame`)."""
        out = kernels.base_frame(*self._maps, self._lon_v0, self._lon_a0, self._t, float(speed_mps), float(accel_mps2),
                                 _contiguous(ref_xy), _contiguous(ref_heading), *self._gradient_band, self._floor)
        return Frame(*out)  # the kernel returns Frame's fields in their order

    def frame_along(self, xy: np.ndarray, vel: np.ndarray, acc: np.ndarray, ref_xy: np.ndarray,
                    ref_heading: np.ndarray) -> Frame:
        """The frame of any trajectory (positions, velocities, accelerations (K, 2), start frame)
        started in the initial state: the base's, or a solved pass's to work about it next. Heading
        ``θ = ψ_ref + atan2(n_ref·v, hypot(max(t_ref·v, 0), v_floor))``, rates its gradients
        (`solvers.kernels.frame_along`)."""
        xy, vel, acc = _contiguous(xy), _contiguous(vel), _contiguous(acc)
        return Frame(xy, vel, acc, *kernels.frame_along(xy, vel, acc, _contiguous(ref_xy), _contiguous(ref_heading),
                                                         *self._gradient_band, self._floor))

    def compose(self, frame: Frame, signals: np.ndarray | None) -> Composition:
        """The trajectory of `signals` ((2, 3, K) from `ComfortQP.signals`; None: all zero, the
        base itself) in `frame` (the module docstring's composition, `solvers.kernels.compose`)."""
        if signals is None:
            floor = np.hypot(np.maximum(frame.v_lon, 0.0), self._floor)
            return Composition(xy=frame.xy, heading=frame.heading, v_lon=frame.v_lon, v_lat=frame.v_lat,
                               accel_frame=frame.acc_frame, heading_gain=floor)
        xy, heading, v_lon, v_lat, accel, gain = kernels.compose(
            _contiguous(signals), frame.xy, frame.heading, frame.cos, frame.sin, frame.rate, frame.rate2, frame.v_lon,
            frame.v_lat, frame.acc_frame, self._floor)
        return Composition(xy=xy, heading=heading, v_lon=v_lon, v_lat=v_lat, accel_frame=accel, heading_gain=gain)


def _contiguous(array: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=np.float64)
