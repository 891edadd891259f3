import numpy as np
import torch

from hybridplan.model.anchors import headings_from_points, kmeans_static_anchors
from hybridplan.model.diffusion import DDIMScheduler


def test_static_anchors_are_kmeans_centres():
    rng = np.random.default_rng(0)
    t = np.arange(1, 9) * 0.5
    speeds = np.concatenate([rng.normal(3, 0.3, 100), rng.normal(10, 0.5, 100), rng.normal(15, 0.5, 100)])
    fut = np.zeros((300, 8, 3))
    fut[..., 0] = speeds[:, None] * t
    fut[200:, :, 1] = 0.3 * t ** 2
    anchors = kmeans_static_anchors(fut, 3, seed=0)
    assert anchors.shape == (3, 8, 3)
    flat = fut[..., :2].reshape(300, -1)
    centres = anchors[..., :2].reshape(3, -1)
    nearest = np.argmin(((flat[:, None] - centres[None]) ** 2).sum(-1), axis=1)
    for k in range(3):
        assert np.allclose(centres[k], flat[nearest == k].mean(0), atol=1e-4)
    assert np.array_equal(anchors, kmeans_static_anchors(fut, 3, seed=0))
    assert np.allclose(anchors[..., 2], headings_from_points(anchors[..., :2]), atol=1e-6)


def test_headings_from_points():
    t = np.arange(1, 9, dtype=float)
    straight = np.stack([t, 0 * t], -1)
    assert np.allclose(headings_from_points(straight), 0)
    left = np.stack([t, 0.2 * t ** 2], -1)
    h = headings_from_points(left)
    assert np.all(np.diff(h) > 0) and h[-1] > 0.5
    standing = np.zeros((8, 2))
    assert np.allclose(headings_from_points(standing), 0)


def test_ddim_schedule_and_step():
    s = DDIMScheduler(1000, 1e-4, 0.02)
    assert s.inference_timesteps(8, 2) == [8, 4]
    assert s.inference_timesteps(8, 1) == [8]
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
