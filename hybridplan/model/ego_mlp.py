"""Ego-status MLP baseline: ego history (ego frame) and command only → 8 poses (x, y, heading).

No map and no agents: the "blind" reference the evaluation compares planners against.

    python -m hybridplan.model.ego_mlp --data CACHE --out checkpoints/ego_mlp.pt [--config YAML] [k=v ...]
"""

from __future__ import annotations

import argparse
import sys
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch
from pydantic import Field
from torch import nn

from hybridplan.config import ConfigError, StrictModel, load_config, to_dict
from hybridplan.data.cache import SampleRow, SceneCache
from hybridplan.data.commonroad import DataError
from hybridplan.model.checkpoint import CheckpointError, load_checkpoint, load_state, save_checkpoint
from hybridplan.model.config import FeatureConfig
from hybridplan.model.features import EGO_DIM, FeatureExtractor, ego_vector
from hybridplan.model.metrics import constant_velocity_plan, plan_metrics
from hybridplan.scene import Scene

OUTPUT_SCALE_M = 10.0
"""The network's x, y outputs are in units of 10 m."""


class EgoMLPConfig(StrictModel):
    hidden: int = Field(128, ge=8, le=2048)
    layers: int = Field(3, ge=1, le=8)
    epochs: int = Field(40, ge=1)
    batch_size: int = Field(256, ge=1)
    lr: float = Field(2e-3, gt=0)
    weight_decay: float = Field(1e-4, ge=0)
    seed: int = 0
    max_samples: int | None = Field(None, ge=1)
    workers: int = Field(2, ge=1)


class EgoMLP(nn.Module):
    def __init__(self, config: EgoMLPConfig):
        super().__init__()
        self.config = config
        dims = [EGO_DIM + 4] + [config.hidden] * config.layers
        layers: list[nn.Module] = []
        for a, b in zip(dims[:-1], dims[1:]):
            layers += [nn.Linear(a, b), nn.ReLU(inplace=True)]
        self.net = nn.Sequential(*layers, nn.Linear(dims[-1], 8 * 3))

    def forward(self, ego: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
        """(B, EGO_DIM) ego features, (B,) command codes → (B, 8, 3) poses in metres / rad."""
        x = torch.cat([ego, nn.functional.one_hot(command.long(), 4).float()], dim=-1)
        out = self.net(x).view(-1, 8, 3)
        return torch.cat([out[..., :2] * OUTPUT_SCALE_M, out[..., 2:]], dim=-1)


class EgoMLPPolicy:
    """`plan(scene)` → (8, 3) poses at 0.5 .. 4 s, ego frame; reads only the ego state and command."""

    def __init__(self, net: EgoMLP, device: str = "cpu"):
        self.device = torch.device(device)
        self.net = net.to(self.device).eval()
        self.config = net.config

    @classmethod
    def from_config(cls, config: dict | EgoMLPConfig | None = None, device: str = "cpu") -> "EgoMLPPolicy":
        cfg = config if isinstance(config, EgoMLPConfig) else load_config(EgoMLPConfig, config)
        torch.manual_seed(cfg.seed)
        return cls(EgoMLP(cfg), device)

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu") -> "EgoMLPPolicy":
        data = load_checkpoint(path, "ego_mlp")
        try:
            cfg = load_config(EgoMLPConfig, data["config"])
        except ConfigError as exc:
            raise CheckpointError(f"{path}: stored config is invalid ({exc})") from None
        net = EgoMLP(cfg)
        load_state(path, net, data["state_dict"])
        return cls(net, device)

    @torch.inference_mode()
    def plan_batch(self, scenes: list[Scene]) -> np.ndarray:
        ego = torch.from_numpy(np.stack([ego_vector(s) for s in scenes])).to(self.device)
        cmd = torch.tensor([int(s.command) for s in scenes], device=self.device)
        return self.net(ego, cmd).cpu().numpy().astype(np.float64)

    def plan(self, scene: Scene) -> np.ndarray:
        return self.plan_batch([scene])[0]


_worker: dict = {}


def _init(root: str, pool_process: bool = True) -> None:
    if pool_process:
        torch.set_num_threads(1)
    _worker["cache"] = SceneCache(root)
    _worker["fx"] = FeatureExtractor(FeatureConfig())


def _extract(rows: list[SampleRow]) -> dict[str, np.ndarray]:
    cache, fx = _worker["cache"], _worker["fx"]
    out: dict[str, list] = {k: [] for k in ("ego", "command", "future_xyh", "agent_boxes", "agent_size", "agent_mask")}
    for row in rows:
        scene = cache.scene(row)
        out["ego"].append(ego_vector(scene.observation()))
        out["command"].append(int(scene.command))
        t = fx.targets(scene)
        for k in ("future_xyh", "agent_boxes", "agent_size", "agent_mask"):
            out[k].append(getattr(t, k))
    return {k: np.stack(v) for k, v in out.items()}


def extract(cache: SceneCache, rows: list[SampleRow], workers: int) -> dict[str, torch.Tensor]:
    chunks = [rows[i:i + 256] for i in range(0, len(rows), 256)]
    if workers > 1:
        with get_context("spawn").Pool(workers, _init, (str(cache.root),)) as pool:
            parts = list(pool.imap(_extract, chunks))
    else:
        _init(str(cache.root), pool_process=False)
        parts = [_extract(c) for c in chunks]
    return {k: torch.from_numpy(np.concatenate([p[k] for p in parts])) for k in parts[0]}


def _metrics(plan: torch.Tensor, data: dict[str, torch.Tensor]) -> dict[str, float]:
    m = plan_metrics(plan, plan[:, None, :, :2], data)
    return {"ade_m": float(m["ade_m"].mean()), "fde_m": float(m["fde_m"].mean()),
            "min_fde_m": float(m["min_fde_m"].mean()), "collision_rate": float(m["collision"].float().mean())}


def train_ego_mlp(cache_dir: str | Path, out: str | Path, config: EgoMLPConfig) -> dict[str, float]:
    """Train on the train split, evaluate on val, save the checkpoint; returns the val metrics."""
    torch.manual_seed(config.seed)
    cache = SceneCache(cache_dir)
    rows = cache.split("train")
    if config.max_samples and config.max_samples < len(rows):
        keep = np.sort(np.random.default_rng(config.seed).choice(len(rows), config.max_samples, replace=False))
        rows = [rows[i] for i in keep]
    train = extract(cache, rows, config.workers)
    val = extract(cache, cache.split("val"), config.workers)
    net = EgoMLP(config)
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    n = len(train["command"])
    steps = config.epochs * max(1, n // config.batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, config.lr, total_steps=steps)
    g = torch.Generator().manual_seed(config.seed)
    for _ in range(config.epochs):
        perm = torch.randperm(n, generator=g)
        for i in range(max(1, n // config.batch_size)):
            idx = perm[i * config.batch_size:(i + 1) * config.batch_size]
            pred = net(train["ego"][idx], train["command"][idx])
            loss = (pred - train["future_xyh"][idx].float()).abs().sum(-1).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
    net.eval()
    with torch.no_grad():
        metrics = _metrics(net(val["ego"], val["command"]), val)
    cv = _metrics(constant_velocity_plan(val), val)
    save_checkpoint(out, "ego_mlp", to_dict(config), net.state_dict(), val_metrics=metrics, cv_val_metrics=cv,
                    val_samples=len(val["command"]), train_samples=n)
    return metrics


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="ego_mlp", description="Train the ego-status MLP baseline.")
    p.add_argument("--data", required=True, help="dataset cache folder")
    p.add_argument("--out", default="checkpoints/ego_mlp.pt")
    p.add_argument("--config", help="YAML with EgoMLPConfig keys")
    p.add_argument("overrides", nargs="*")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        cfg = load_config(EgoMLPConfig, args.config, args.overrides)
        metrics = train_ego_mlp(args.data, args.out, cfg)
    except (ConfigError, CheckpointError, DataError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"ego MLP val: {metrics}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
