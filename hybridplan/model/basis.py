r"""Smooth trajectories by construction: constant velocity plus a low-order polynomial residual.

Every trajectory the model handles (static and dynamic anchors, diffusion samples, refined
outputs, agent forecasts) is, in its own frame (x forward, y left, origin at t0)::

    p(t) = v0 · t · e_x  +  Σ_{j=2}^{5} c_j (t / T)^j,        T = 4 s,  c_j ∈ R²  (metres)

so p(0) = 0 and p'(0) = (v0, 0): the plan starts where the vehicle is, at its current speed,
along its heading. The residual lives in a 4-dimensional space per axis; human futures fit it to
6 cm RMS (val). Coefficients are kept in an orthonormal basis `Q` of that space at the 8 pose
times (`Q = qr([(t_k/T)^j])`), so a coefficient vector `a` (4, 2) is in metres and
‖Q a‖ over the 8 poses equals ‖a‖. Headings are never regressed: they are the direction of the
analytic velocity p'(t), held where the speed falls below `min_speed_mps` or the motion would
point backwards (a stop), so a stopping plan never turns round.
"""

from __future__ import annotations

import numpy as np
import torch

HORIZON_S = 4.0
POSE_TIMES_S = np.arange(1, 9) * 0.5
POWERS = np.arange(2, 6)
COEFFS = len(POWERS)
MIN_SPEED_MPS = 0.5
"""Below this speed (of the analytic velocity) a pose keeps the previous heading."""


def _monomials(times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(len(t), 4) values (t/T)^j and their time derivatives j t^(j-1) / T^j."""
    tau = np.asarray(times_s, dtype=np.float64)[:, None] / HORIZON_S
    return tau ** POWERS, POWERS * tau ** (POWERS - 1) / HORIZON_S


_M_POSES, _ = _monomials(POSE_TIMES_S)
_Q, _R = np.linalg.qr(_M_POSES)
_R_INV = np.linalg.inv(_R)


def basis_at(times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity matrices (len(t), 4) mapping coefficients `a` to the residual and its
    time derivative at `times_s` (seconds after t0)."""
    m, dm = _monomials(times_s)
    return m @ _R_INV, dm @ _R_INV


def residual_coefficients(xy_m: np.ndarray, speed_mps: np.ndarray) -> np.ndarray:
    """Least-squares coefficients (..., 4, 2) of trajectories (..., 8, 2) given their t0 speeds (...)."""
    xy = np.array(xy_m, dtype=np.float64)
    xy[..., 0] -= np.asarray(speed_mps, dtype=np.float64)[..., None] * POSE_TIMES_S
    return np.einsum("kj,...kd->...jd", _Q, xy)


def heading_from_velocity(vel: torch.Tensor, min_speed_mps: float = MIN_SPEED_MPS) -> torch.Tensor:
    """Headings (..., T) from velocities (..., T, 2): the direction of motion, held (from 0, the
    t0 heading) where the speed is below `min_speed_mps` or the velocity points backwards
    against the previous heading."""
    raw = torch.atan2(vel[..., 1], vel[..., 0])
    speed = vel.norm(dim=-1)
    out = []
    last = torch.zeros_like(raw[..., 0])
    for k in range(raw.shape[-1]):
        forward = vel[..., k, 0] * last.cos() + vel[..., k, 1] * last.sin() > 0
        last = torch.where((speed[..., k] >= min_speed_mps) & forward, raw[..., k], last)
        out.append(last)
    return torch.stack(out, dim=-1)


class TrajectoryBasis(torch.nn.Module):
    """Torch side of the basis: coefficients ↔ poses, with the constant-velocity base."""

    def __init__(self):
        super().__init__()
        pos, vel = basis_at(POSE_TIMES_S)
        self.register_buffer("q", torch.tensor(pos, dtype=torch.float32), persistent=False)     # (8, 4), = Q
        self.register_buffer("dq", torch.tensor(vel, dtype=torch.float32), persistent=False)    # (8, 4)
        self.register_buffer("t", torch.tensor(POSE_TIMES_S, dtype=torch.float32), persistent=False)

    def base(self, speed_mps: torch.Tensor) -> torch.Tensor:
        """Constant-velocity poses (..., 8, 2) for t0 speeds (...)."""
        x = speed_mps[..., None] * self.t
        return torch.stack([x, torch.zeros_like(x)], dim=-1)

    def points(self, coeffs: torch.Tensor, speed_mps: torch.Tensor) -> torch.Tensor:
        """Poses (..., 8, 2) from coefficients (..., 4, 2) and speeds broadcastable to (...)."""
        return self.base(speed_mps) + torch.einsum("kj,...jd->...kd", self.q, coeffs)

    def coefficients(self, xy_m: torch.Tensor, speed_mps: torch.Tensor) -> torch.Tensor:
        """Least-squares projection of poses (..., 8, 2) onto the basis → (..., 4, 2)."""
        return torch.einsum("kj,...kd->...jd", self.q, xy_m - self.base(speed_mps))

    def velocity(self, coeffs: torch.Tensor, speed_mps: torch.Tensor) -> torch.Tensor:
        """Analytic velocities (..., 8, 2) at the pose times."""
        v = torch.einsum("kj,...jd->...kd", self.dq, coeffs)
        return v + torch.stack([speed_mps[..., None].expand_as(v[..., 0]), torch.zeros_like(v[..., 0])], dim=-1)

    def poses(self, coeffs: torch.Tensor, speed_mps: torch.Tensor) -> torch.Tensor:
        """(x, y, heading) poses (..., 8, 3); heading from the analytic velocity."""
        heading = heading_from_velocity(self.velocity(coeffs, speed_mps))
        return torch.cat([self.points(coeffs, speed_mps), heading[..., None]], dim=-1)
