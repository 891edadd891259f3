"""The smooth residual basis: known answers for constant velocity, polynomials, headings and stops."""

import numpy as np
import torch

from hybridplan.model.basis import POSE_TIMES_S, TrajectoryBasis, basis_at, heading_from_velocity, residual_coefficients


def test_basis_is_orthonormal_at_the_pose_times():
    q, _ = basis_at(POSE_TIMES_S)
    assert np.allclose(q.T @ q, np.eye(4), atol=1e-10)
    dense, _ = basis_at(np.array([0.0]))
    assert np.allclose(dense, 0.0), "every residual starts at the origin"


def test_constant_velocity_has_zero_residual_and_zero_heading():
    b = TrajectoryBasis()
    speed = torch.tensor([7.0])
    cv = b.base(speed)
    assert torch.allclose(b.coefficients(cv, speed), torch.zeros(1, 4, 2), atol=1e-5)
    poses = b.poses(torch.zeros(1, 4, 2), speed)
    assert torch.allclose(poses[0, :, 0], 7.0 * torch.tensor(POSE_TIMES_S, dtype=torch.float32))
    assert torch.all(poses[..., 1:] == 0)


def test_polynomial_round_trip_and_analytic_velocity():
    t = POSE_TIMES_S
    x = 5.0 * t + 0.3 * t ** 2 - 0.02 * t ** 3
    y = 0.1 * t ** 2 + 0.004 * t ** 5
    a = residual_coefficients(np.stack([x, y], -1), 5.0)
    b = TrajectoryBasis()
    back = b.points(torch.tensor(a, dtype=torch.float32)[None], torch.tensor([5.0]))[0].numpy()
    assert np.allclose(back, np.stack([x, y], -1), atol=1e-4)
    vel = b.velocity(torch.tensor(a, dtype=torch.float32)[None], torch.tensor([5.0]))[0].numpy()
    assert np.allclose(vel[:, 0], 5.0 + 0.6 * t - 0.06 * t ** 2, atol=1e-4)
    assert np.allclose(vel[:, 1], 0.2 * t + 0.02 * t ** 4, atol=1e-4)


def test_heading_follows_motion_and_never_turns_round_at_a_stop():
    left = torch.tensor([[[3.0, 0.0], [3.0, 1.0], [2.0, 2.0], [0.0, 3.0]]])
    h = heading_from_velocity(left)[0]
    assert torch.allclose(h, torch.tensor([0.0, np.arctan2(1, 3), np.pi / 4, np.pi / 2], dtype=torch.float32))
    stopping = torch.tensor([[[2.0, 0.0], [0.3, 0.0], [-0.6, 0.0], [-2.0, 0.01]]])
    assert torch.all(heading_from_velocity(stopping) == 0), "slow or backwards steps keep the previous heading"
