"""Static anchors (k-means of human futures in the residual space of `basis`) and their normalisation.

A static anchor is a residual `a` (4, 2) from constant velocity (`hybridplan.model.basis`), so the
same vocabulary adapts to every t0 speed: at speed v0 anchor k is `v0·t·e_x + Q a_k`. On the
val split 16 residual anchors cover the human futures with a min-over-anchors ADE of 1.02 m,
against 1.69 m for 16 k-means centres of the absolute trajectories.
"""

from __future__ import annotations

import numpy as np
import torch
from sklearn.cluster import KMeans

from hybridplan.model.basis import residual_coefficients


def kmeans_static_anchors(future_xyh: np.ndarray, speed_mps: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """k-means (scikit-learn, fixed seed) of the residual coefficients of human futures
    (N, 8, ≥2) at t0 speeds (N,) → anchors (k, 4, 2), sorted by their final residual x, then y."""
    coeffs = residual_coefficients(np.asarray(future_xyh)[..., :2], speed_mps)
    flat = coeffs.reshape(len(coeffs), -1)
    if len(flat) < k:
        raise ValueError(f"k-means needs at least {k} trajectories, got {len(flat)}")
    centres = KMeans(n_clusters=k, random_state=seed, n_init=10).fit(flat).cluster_centers_.reshape(k, -1, 2)
    order = np.lexsort((centres[:, 0, 1], centres[:, 0, 0]))
    return centres[order].astype(np.float32)


def coefficient_scale(anchors: np.ndarray, margin: float, floor_m: float = 0.25) -> np.ndarray:
    """Half-ranges (4, 2) that map residual coefficients to the diffusion's [-1, 1]: the largest |a|
    over the static anchors times `margin` (at least `floor_m`), so every static anchor lies inside
    and the noise of each dimension is on the scale of that dimension's spread of anchors."""
    return np.maximum(np.abs(np.asarray(anchors)).max(axis=0) * margin, floor_m).astype(np.float32)


class CoefficientNorm(torch.nn.Module):
    """Residual coefficients (m) ↔ the diffusion's normalised space (per-dimension half-ranges)."""

    def __init__(self, scale: torch.Tensor):
        super().__init__()
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32).clone())

    def normalise(self, coeffs: torch.Tensor) -> torch.Tensor:
        return coeffs / self.scale

    def denormalise(self, coeffs_n: torch.Tensor) -> torch.Tensor:
        return coeffs_n * self.scale
