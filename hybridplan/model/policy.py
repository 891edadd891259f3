"""Inference API: scenes in, refined candidate trajectories with scores out (`AnchDrivePolicy`)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from hybridplan.config import ConfigError, load_config, to_dict
from hybridplan.model.checkpoint import CheckpointError, load_checkpoint, load_state
from hybridplan.model.command import CommandProvider, SceneCommandProvider
from hybridplan.model.config import ModelConfig
from hybridplan.model.features import FeatureExtractor, collate
from hybridplan.model.network import AnchDriveNet
from hybridplan.scene import Scene


@dataclass(frozen=True)
class Proposals:
    """Candidates for one scene, ego frame at t0, poses at 0.5 .. 4 s."""

    trajectories_xyh: np.ndarray    # (M, 8, 3) refined candidates
    scores: np.ndarray              # (M,) confidence in [0, 1]
    anchors_xyh: np.ndarray         # (M, 8, 3) hybrid anchor each candidate started from
    anchor_source: tuple[str, ...]  # "static" or the dynamic head name

    @property
    def best_xyh(self) -> np.ndarray:
        return self.trajectories_xyh[int(np.argmax(self.scores))]


class AnchDrivePolicy:
    """Wraps a trained (or fresh) `AnchDriveNet` with feature extraction and seeded sampling.

    `seed` seeds the anchor noise of every call afresh, so the same scene always gives the same
    proposals. The command comes from `command_provider` (default: `scene.command`).
    Creating a policy turns on torch's flush-denormal mode (process-wide): on CPU, denormal
    floats in attention made inference and training several times slower.
    """

    def __init__(self, net: AnchDriveNet, device: str = "cpu", denoising_steps: int | None = None, seed: int = 0,
                 command_provider: CommandProvider | None = None):
        torch.set_flush_denormal(True)
        self.net = net.to(device).eval()
        self.device = torch.device(device)
        self.config: ModelConfig = net.config
        self.denoising_steps = denoising_steps or self.config.diffusion.denoising_steps
        if not 1 <= self.denoising_steps <= 5:
            raise ValueError(f"denoising_steps must be 1..5, got {self.denoising_steps}")
        self.seed = seed
        self.features = FeatureExtractor(self.config.features)
        self.command_provider = command_provider or SceneCommandProvider()
        self.static_anchors_xyh = net.static_anchors.cpu().numpy().copy()

    @classmethod
    def from_config(cls, config: dict | ModelConfig | None = None, static_anchors_xyh: np.ndarray | None = None,
                    **kwargs) -> "AnchDrivePolicy":
        """An untrained model (tests, benchmarks); static anchors default to straight lines at 0..20 m/s."""
        cfg = config if isinstance(config, ModelConfig) else load_config(ModelConfig, config)
        if static_anchors_xyh is None:
            k = cfg.anchors.num_static
            speeds = np.linspace(0.0, 20.0, k)
            t = np.arange(1, 9) * 0.5
            static_anchors_xyh = np.zeros((k, 8, 3), np.float32)
            static_anchors_xyh[..., 0] = speeds[:, None] * t
        torch.manual_seed(cfg.train.seed)
        return cls(AnchDriveNet(cfg, torch.as_tensor(static_anchors_xyh, dtype=torch.float32)), **kwargs)

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu", denoising_steps: int | None = None,
                        seed: int = 0, command_provider: CommandProvider | None = None) -> "AnchDrivePolicy":
        data = load_checkpoint(path, "anchdrive")
        try:
            cfg = load_config(ModelConfig, data["config"])
        except ConfigError as exc:
            raise CheckpointError(f"{path}: stored config is invalid ({exc})") from None
        anchors = data.get("static_anchors_xyh")
        if not isinstance(anchors, torch.Tensor):
            raise CheckpointError(f"{path}: no static anchors")
        try:
            net = AnchDriveNet(cfg, anchors)
        except ValueError as exc:
            raise CheckpointError(f"{path}: {exc}") from None
        load_state(path, net, data["state_dict"])
        return cls(net, device=device, denoising_steps=denoising_steps, seed=seed, command_provider=command_provider)

    def config_dict(self) -> dict:
        return to_dict(self.config)

    def _batch(self, scenes: list[Scene]) -> dict[str, torch.Tensor]:
        feats = []
        for scene in scenes:
            obs = scene.observation()
            cmd = self.command_provider.command(obs)
            if cmd != obs.command:
                obs = replace(obs, command=cmd)
            feats.append(self.features(obs))
        return {k: v.to(self.device) for k, v in collate(feats).items()}

    @torch.inference_mode()
    def propose_batch(self, scenes: list[Scene]) -> list[Proposals]:
        if not scenes:
            return []
        batch = self._batch(scenes)
        gen = torch.Generator(device=self.device).manual_seed(self.seed)
        traj, scores, anchors = self.net.sample(batch, self.denoising_steps, gen)
        traj, scores, anchors = traj.cpu().numpy(), scores.cpu().numpy(), anchors.cpu().numpy()
        src = self.net.anchor_sources
        return [Proposals(traj[i].astype(np.float64), scores[i].astype(np.float64), anchors[i].astype(np.float64), src)
                for i in range(len(scenes))]

    def propose(self, scene: Scene) -> Proposals:
        return self.propose_batch([scene])[0]
