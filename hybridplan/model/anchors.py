"""Static anchors (k-means of human futures), trajectory normalisation and heading from points."""

from __future__ import annotations

import numpy as np
import torch
from sklearn.cluster import KMeans

from hybridplan.model.config import NormConfig


def headings_from_points(xy_m: np.ndarray, min_step_m: float = 0.2) -> np.ndarray:
    """Heading (rad) at each pose of (..., 8, 2) trajectories from the ego origin, from point differences.

    Each heading is the direction of the step that ends at that pose; steps shorter than
    `min_step_m` (a standing vehicle) keep the previous heading, starting from 0 (ego heading).
    """
    xy = np.asarray(xy_m, dtype=np.float64)
    prev = np.concatenate([np.zeros_like(xy[..., :1, :]), xy[..., :-1, :]], axis=-2)
    d = xy - prev
    raw = np.arctan2(d[..., 1], d[..., 0])
    moving = np.linalg.norm(d, axis=-1) >= min_step_m
    out = np.zeros(raw.shape)
    last = np.zeros(raw.shape[:-1])
    for i in range(raw.shape[-1]):
        last = np.where(moving[..., i], raw[..., i], last)
        out[..., i] = last
    return out


def kmeans_static_anchors(future_xyh: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """k-means (scikit-learn, fixed seed) over the x, y of human futures (N, 8, 3) → anchors (k, 8, 3).

    Clusters are sorted by their final x, then y, so the order does not depend on the solver.
    """
    xy = np.asarray(future_xyh, dtype=np.float64)[..., :2].reshape(len(future_xyh), -1)
    if len(xy) < k:
        raise ValueError(f"k-means needs at least {k} trajectories, got {len(xy)}")
    km = KMeans(n_clusters=k, random_state=seed, n_init=10).fit(xy)
    centres = km.cluster_centers_.reshape(k, -1, 2)
    order = np.lexsort((centres[:, -1, 1], centres[:, -1, 0]))
    centres = centres[order]
    return np.concatenate([centres, headings_from_points(centres)[..., None]], axis=-1).astype(np.float32)


class TrajectoryNorm:
    """Maps ego-frame x, y (m) to [-1, 1] with the fixed ranges of `NormConfig`, and back."""

    def __init__(self, config: NormConfig):
        lo = torch.tensor([config.x_range_m[0], config.y_range_m[0]], dtype=torch.float32)
        hi = torch.tensor([config.x_range_m[1], config.y_range_m[1]], dtype=torch.float32)
        self.centre = (hi + lo) / 2
        self.half = (hi - lo) / 2

    def normalise(self, xy_m: torch.Tensor) -> torch.Tensor:
        return (xy_m - self.centre.to(xy_m)) / self.half.to(xy_m)

    def denormalise(self, xy_n: torch.Tensor) -> torch.Tensor:
        return xy_n * self.half.to(xy_n) + self.centre.to(xy_n)
