import numpy as np
import torch

from hybridplan.model.anchors import coefficient_scale, kmeans_static_anchors
from hybridplan.model.basis import POSE_TIMES_S, residual_coefficients
from hybridplan.model.diffusion import DDIMScheduler


def _futures():
    rng = np.random.default_rng(0)
    t = POSE_TIMES_S
    speeds = rng.uniform(2, 20, 300)
    fut = np.zeros((300, 8, 3))
    accel = np.concatenate([np.full(100, -1.0), np.zeros(100), np.full(100, 1.0)])
    fut[..., 0] = speeds[:, None] * t + 0.5 * accel[:, None] * t ** 2
    fut[200:, :, 1] = 0.3 * t ** 2
    return fut, speeds


def test_static_anchors_are_kmeans_centres_of_residuals():
    fut, speeds = _futures()
    anchors = kmeans_static_anchors(fut, speeds, 3, seed=0)
    assert anchors.shape == (3, 4, 2)
    flat = residual_coefficients(fut[..., :2], speeds).reshape(300, -1)
    centres = anchors.reshape(3, -1)
    nearest = np.argmin(((flat[:, None] - centres[None]) ** 2).sum(-1), axis=1)
    for k in range(3):
        assert np.allclose(centres[k], flat[nearest == k].mean(0), atol=1e-4)
    assert sorted(np.bincount(nearest).tolist()) == [100, 100, 100], "the speed is factored out: 3 manoeuvres"
    assert np.array_equal(anchors, kmeans_static_anchors(fut, speeds, 3, seed=0))


def test_coefficient_scale_covers_every_anchor():
    fut, speeds = _futures()
    anchors = kmeans_static_anchors(fut, speeds, 3, seed=0)
    scale = coefficient_scale(anchors * 5.0, 1.1)
    assert np.all(np.abs(anchors * 5.0) <= scale / 1.1 * (1 + 1e-5)) and np.all(scale >= 0.25)
    assert np.allclose(scale[0], np.abs(anchors[:, 0] * 5.0).max(0) * 1.1), "the widest anchor sets the range"


def test_ddim_schedule_and_step():
    s = DDIMScheduler(1000, 1e-4, 0.02)
    assert s.inference_timesteps(8, 2) == [8, 4]
    assert s.inference_timesteps(8, 1) == [8]
    assert s.inference_timesteps(0, 1) == [0]
    assert len(s.inference_timesteps(8, 5)) == 5
    a = s.alphas_cumprod
    assert torch.all(a[1:] < a[:-1]) and abs(float(a[0]) - (1 - 1e-4)) < 1e-7
    x0 = torch.randn(3, 5, 8, 2)
    eps = torch.randn_like(x0)
    x8 = s.add_noise(x0, eps, 8)
    x4 = s.step(x0, 8, x8, 4)
    assert torch.allclose(x4, s.add_noise(x0, eps, 4), atol=1e-5)
    assert torch.allclose(s.step(x0, 4, x4, -1), x0, atol=1e-6)
    std50 = float((1 - a[49]).sqrt())
    assert 0.08 < std50 < 0.11
