"""Helpers that must exist twice give the same numbers: angle wrapping on both sides of the
`solvers` / `hybridplan` boundary, box corners in numpy and in torch (the model's losses)."""

from __future__ import annotations

import numpy as np
import torch

from hybridplan.geometry import box_corners
from hybridplan.model.metrics import box_corners as box_corners_torch
from hybridplan.scene import wrap_angle
from solvers.trajectory import wrap_angle as wrap_angle_solvers


def test_angle_wrapping_twins_agree_bit_for_bit():
    angles = np.concatenate([np.linspace(-20.0, 20.0, 4001), np.pi * np.arange(-7, 8), [np.nextafter(np.pi, 0.0)]])
    wrapped = wrap_angle(angles)
    np.testing.assert_array_equal(wrapped, wrap_angle_solvers(angles))
    assert wrapped.min() >= -np.pi and wrapped.max() < np.pi


def test_box_corner_twins_agree():
    rng = np.random.default_rng(3)
    xy, heading = rng.normal(0.0, 30.0, (50, 2)), rng.uniform(-4.0, 4.0, 50)
    length, width = rng.uniform(0.5, 20.0, 50), rng.uniform(0.3, 3.0, 50)
    want = box_corners(xy, heading, length, width)
    xyh = torch.from_numpy(np.column_stack([xy, heading]))
    got = box_corners_torch(xyh, torch.from_numpy(length), torch.from_numpy(width)).numpy()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # front-left, front-right, rear-right, rear-left of a box heading +y
    np.testing.assert_allclose(box_corners(np.zeros(2), np.pi / 2, 4.0, 2.0), [[-1, 2], [1, 2], [1, -2], [-1, -2]],
                               atol=1e-12)
