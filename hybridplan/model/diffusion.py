"""A small DDIM scheduler (deterministic, eta = 0) for truncated diffusion on trajectories.

Betas are "scaled linear" (linear in sqrt(beta)) from `beta_start` to `beta_end` over
`train_timesteps`. The network predicts the clean sample x0; `step` turns that prediction into
the sample at the previous (less noisy) timestep.
"""

from __future__ import annotations

import numpy as np
import torch


class DDIMScheduler:
    def __init__(self, train_timesteps: int = 1000, beta_start: float = 1e-4, beta_end: float = 0.02):
        betas = torch.linspace(beta_start ** 0.5, beta_end ** 0.5, train_timesteps, dtype=torch.float64) ** 2
        self.train_timesteps = train_timesteps
        self.alphas_cumprod = torch.cumprod(1.0 - betas, dim=0).float()

    def alpha_bar(self, t: torch.Tensor | int, like: torch.Tensor) -> torch.Tensor:
        """ᾱ_t broadcast to `like`; t < 0 means the clean end of the chain (ᾱ = 1)."""
        t = torch.as_tensor(t, device=self.alphas_cumprod.device).long()
        a = torch.where(t >= 0, self.alphas_cumprod[t.clamp(min=0)], torch.ones((), dtype=torch.float32))
        a = a.to(like.device, like.dtype)
        return a.reshape(a.shape + (1,) * (like.dim() - a.dim()))

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor | int) -> torch.Tensor:
        """Forward process: x_t = sqrt(ᾱ_t) x0 + sqrt(1 - ᾱ_t) ε (t per batch row or scalar)."""
        a = self.alpha_bar(t, x0)
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def inference_timesteps(self, start_t: int, steps: int) -> list[int]:
        """`steps` descending timesteps from `start_t` (e.g. 8, 2 steps → [8, 4]); the chain ends at 0."""
        ts = np.round(np.linspace(start_t, 0, steps + 1)[:-1]).astype(int).tolist()
        if len(set(ts)) != len(ts):
            raise ValueError(f"{steps} steps do not fit below t = {start_t}")
        return ts

    def step(self, x0_pred: torch.Tensor, t: int, x_t: torch.Tensor, t_prev: int) -> torch.Tensor:
        """One DDIM update from timestep t to t_prev (< t; -1 returns x0_pred itself).

        ε is recovered from x_t and the predicted x0, then x_{t_prev} = sqrt(ᾱ_prev) x0 + sqrt(1 - ᾱ_prev) ε.
        """
        if t_prev >= t:
            raise ValueError(f"t_prev {t_prev} must be below t {t}")
        a_t, a_prev = self.alpha_bar(t, x_t), self.alpha_bar(t_prev, x_t)
        eps = (x_t - a_t.sqrt() * x0_pred) / (1 - a_t).sqrt()
        return a_prev.sqrt() * x0_pred + (1 - a_prev).sqrt() * eps
