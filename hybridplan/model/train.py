"""`train`: fit AnchDrive on a dataset cache, with validation, CSV log, checkpoints, resume and DDP.

    python -m hybridplan.model.train --config configs/model/anchdrive.yaml --data CACHE [--out DIR]
        [--resume CKPT] [--epochs N] [--max-samples N] [--features DIR] [key=value ...]

Run under `torchrun --nproc_per_node N` for data-parallel training (gloo on CPU, nccl on CUDA).
Features are extracted once per split into a tensor file (`--features`, default OUT/features)
and reused by later runs with the same feature config and samples.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import os
import sys
import time
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from hybridplan.config import ConfigError, load_config, to_dict
from hybridplan.data.cache import SampleRow, SceneCache
from hybridplan.data.commonroad import DataError
from hybridplan.model.anchors import kmeans_static_anchors
from hybridplan.model.checkpoint import CheckpointError, load_checkpoint, load_state, save_checkpoint
from hybridplan.model.config import FeatureConfig, ModelConfig
from hybridplan.model.features import FEATURE_KEYS, TARGET_KEYS, FeatureExtractor
from hybridplan.model.metrics import constant_velocity_plan, plan_metrics
from hybridplan.model.network import AnchDriveNet

FEATURE_CACHE_VERSION = 1
LOG_COLUMNS = ["epoch", "step", "lr", "train_loss", "train_traj", "train_score", "train_dyn_wta", "train_dyn_all",
               "val_ade_m", "val_fde_m", "val_min_fde_m", "val_collision_rate", "epoch_s"]

_worker: dict = {}


def _init_worker(cache_root: str, feature_cfg: dict, pool_process: bool = True) -> None:
    if pool_process:
        torch.set_num_threads(1)
    _worker["cache"] = SceneCache(cache_root)
    _worker["fx"] = FeatureExtractor(FeatureConfig(**feature_cfg))


def _extract(rows: list[SampleRow]) -> dict[str, np.ndarray]:
    cache, fx = _worker["cache"], _worker["fx"]
    feats, targets = [], []
    for row in rows:
        scene = cache.scene(row)
        feats.append(fx(scene.observation()))
        targets.append(fx.targets(scene))
    out = {k: np.stack([getattr(f, k) for f in feats]) for k in FEATURE_KEYS}
    out.update({k: np.stack([getattr(t, k) for t in targets]) for k in TARGET_KEYS})
    return out


def feature_cache_path(features_dir: Path, split: str, rows: list[SampleRow], config: FeatureConfig) -> Path:
    key = json.dumps([FEATURE_CACHE_VERSION, to_dict(config), [(r.stem, r.ego_id, r.t0_step) for r in rows]])
    return features_dir / f"{split}-{len(rows)}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.pt"


def build_features(cache: SceneCache, rows: list[SampleRow], config: FeatureConfig, path: Path, workers: int,
                   progress: bool = True, desc: str = "features") -> dict[str, torch.Tensor]:
    """Extract features and targets of `rows` (in parallel) into one tensor file; reuse it if present."""
    if path.is_file():
        try:
            return torch.load(path, weights_only=True)
        except Exception:
            path.unlink()
    chunks = [rows[i:i + 128] for i in range(0, len(rows), 128)]
    parts: list[dict[str, np.ndarray]] = []
    bar = tqdm(total=len(rows), desc=desc, unit="scene", disable=not progress, mininterval=5)
    if workers > 1:
        with get_context("spawn").Pool(workers, _init_worker, (str(cache.root), to_dict(config))) as pool:
            for part in pool.imap(_extract, chunks):
                parts.append(part)
                bar.update(len(part["command"]))
    else:
        _init_worker(str(cache.root), to_dict(config), pool_process=False)
        for chunk in chunks:
            parts.append(_extract(chunk))
            bar.update(len(chunk))
    bar.close()
    data = {k: torch.from_numpy(np.concatenate([p[k] for p in parts])) for k in parts[0]}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(data, tmp)
    tmp.replace(path)
    return data


class BatchDataset(torch.utils.data.Dataset):
    """Index-batch access to a dict of tensors (one gather per key per batch)."""

    def __init__(self, data: dict[str, torch.Tensor]):
        self.data = data
        self.n = len(data["command"])

    def __len__(self):
        return self.n

    def __getitem__(self, idx):
        idx = torch.as_tensor(idx)
        return {k: v[idx] for k, v in self.data.items()}


def epoch_batches(n: int, batch_size: int, seed: int, epoch: int, rank: int, world: int) -> list[list[int]]:
    """Seeded shuffle, sharded over ranks (equal counts per rank), cut into full batches."""
    g = torch.Generator().manual_seed(seed * 1000 + epoch)
    perm = torch.randperm(n, generator=g)
    per_rank = n // world
    mine = perm[rank * per_rank:(rank + 1) * per_rank].tolist()
    nb = max(1, len(mine) // batch_size)
    return [mine[i * batch_size:(i + 1) * batch_size] for i in range(nb)]


def to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


@torch.no_grad()
def evaluate(net: AnchDriveNet, data: dict[str, torch.Tensor], device: torch.device, steps: int,
             seed: int = 0, batch_size: int = 256) -> dict[str, float]:
    """Top-scored-mode ADE/FDE, min-over-modes FDE and collision rate over a feature tensor dict."""
    was_training = net.training
    net.eval()
    sums = {"ade_m": 0.0, "fde_m": 0.0, "min_fde_m": 0.0, "collision": 0.0}
    n = len(data["command"])
    for i in range(0, n, batch_size):
        batch = to_device({k: v[i:i + batch_size] for k, v in data.items()}, device)
        gen = torch.Generator(device=device).manual_seed(seed)
        traj, scores, _ = net.sample(batch, steps, gen)
        top = traj[torch.arange(len(traj), device=device), scores.argmax(dim=1)]
        m = plan_metrics(top, traj[..., :2], batch)
        for k in sums:
            sums[k] += float(m[k].float().sum())
    net.train(was_training)
    out = {k: v / max(n, 1) for k, v in sums.items()}
    out["collision_rate"] = out.pop("collision")
    return out


def baseline_metrics(data: dict[str, torch.Tensor]) -> dict[str, float]:
    """Constant-velocity extrapolation on the same samples (single mode: min FDE = FDE)."""
    plan = constant_velocity_plan(data)
    m = plan_metrics(plan, plan[:, None, :, :2], data)
    return {"ade_m": float(m["ade_m"].mean()), "fde_m": float(m["fde_m"].mean()),
            "min_fde_m": float(m["min_fde_m"].mean()), "collision_rate": float(m["collision"].float().mean())}


def lr_factor(step: int, warmup: int, total: int) -> float:
    if step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return 0.5 * (1 + math.cos(math.pi * progress))


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="hybridplan train", description="Train the AnchDrive model.")
    p.add_argument("--config", required=True, help="model config YAML (configs/model/*.yaml)")
    p.add_argument("--data", required=True, help="dataset cache folder (hybridplan data build)")
    p.add_argument("--out", default="runs/anchdrive", help="output folder: checkpoint.pt, train_log.csv")
    p.add_argument("--resume", help="checkpoint to resume from (its static anchors and state)")
    p.add_argument("--epochs", type=int, help="override train.epochs")
    p.add_argument("--max-samples", type=int, help="override train.max_samples")
    p.add_argument("--features", help="feature tensor cache folder (default OUT/features)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("overrides", nargs="*", help="config overrides key=value, e.g. train.lr=5e-4")
    return p.parse_args(argv)


def _select_rows(rows: list[SampleRow], limit: int | None, seed: int) -> list[SampleRow]:
    if limit is None or limit >= len(rows):
        return rows
    keep = np.sort(np.random.default_rng(seed).choice(len(rows), limit, replace=False))
    return [rows[i] for i in keep]


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return _run(args)
    except (ConfigError, CheckpointError, DataError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    overrides = list(args.overrides)
    if args.epochs is not None:
        overrides.append(f"train.epochs={args.epochs}")
    if args.max_samples is not None:
        overrides.append(f"train.max_samples={args.max_samples}")
    cfg = load_config(ModelConfig, args.config, overrides)
    tc = cfg.train

    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = torch.cuda.is_available()
    if world > 1:
        dist.init_process_group(backend="nccl" if cuda else "gloo")
    device = torch.device(f"cuda:{local_rank}" if cuda else "cpu")
    if cuda:
        torch.cuda.set_device(device)
    torch.set_num_threads(tc.threads or max(1, (os.cpu_count() or 1) // world))
    torch.set_flush_denormal(True)
    main_rank = rank == 0
    progress = main_rank and not args.no_progress

    out = Path(args.out)
    features_dir = Path(args.features) if args.features else out / "features"
    cache = SceneCache(args.data)
    train_rows = _select_rows(cache.split("train"), tc.max_samples, tc.seed)
    val_rows = _select_rows(cache.split("val"), tc.max_val_samples, tc.seed)
    train_path = feature_cache_path(features_dir, "train", train_rows, cfg.features)
    val_path = feature_cache_path(features_dir, "val", val_rows, cfg.features)
    val_data = None
    if main_rank:
        train_data = build_features(cache, train_rows, cfg.features, train_path, tc.feature_workers, progress,
                                    "train features")
        val_data = build_features(cache, val_rows, cfg.features, val_path, tc.feature_workers, progress,
                                  "val features")
    if world > 1:
        dist.barrier()
    if not main_rank:
        train_data = torch.load(train_path, weights_only=True)

    start_epoch, step = 0, 0
    resume = load_checkpoint(args.resume, "anchdrive") if args.resume else None
    if resume is not None:
        anchors = resume["static_anchors_xyh"]
        if anchors.shape[0] != cfg.anchors.num_static:
            raise CheckpointError(f"{args.resume}: {anchors.shape[0]} static anchors, config asks for "
                                  f"{cfg.anchors.num_static}")
    else:
        anchors = torch.from_numpy(kmeans_static_anchors(train_data["future_xyh"].numpy(), cfg.anchors.num_static,
                                                         cfg.anchors.kmeans_seed))
    torch.manual_seed(tc.seed)
    net = AnchDriveNet(cfg, anchors).to(device)
    opt = torch.optim.AdamW(net.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    if resume is not None:
        load_state(args.resume, net, resume["state_dict"])
        if "optimizer" in resume:
            opt.load_state_dict(resume["optimizer"])
        start_epoch = int(resume.get("epoch", -1)) + 1
        step = int(resume.get("step", 0))
    torch.manual_seed(tc.seed * 7919 + rank + start_epoch)
    model = torch.nn.parallel.DistributedDataParallel(net, device_ids=[local_rank] if cuda else None) \
        if world > 1 else net

    dataset = BatchDataset(train_data)
    n_batches = len(epoch_batches(len(dataset), tc.batch_size, tc.seed, 0, rank, world))
    total_steps = n_batches * tc.epochs
    log_path = out / "train_log.csv"
    cv = None
    if main_rank:
        out.mkdir(parents=True, exist_ok=True)
        if not (resume is not None and log_path.is_file()):
            with open(log_path, "w", newline="") as fh:
                csv.writer(fh).writerow(LOG_COLUMNS)
        cv = baseline_metrics(val_data)
        print(f"train {len(train_rows)} samples, val {len(val_rows)}; params "
              f"{sum(p.numel() for p in net.parameters())}; world {world}; device {device}", flush=True)
        print(f"constant velocity on val: {json.dumps(cv)}", flush=True)

    metrics: dict[str, float] = {}
    for epoch in range(start_epoch, tc.epochs):
        t_epoch = time.perf_counter()
        batches = epoch_batches(len(dataset), tc.batch_size, tc.seed, epoch, rank, world)
        loader = torch.utils.data.DataLoader(dataset, batch_size=None, sampler=batches, num_workers=tc.num_workers)
        model.train()
        sums: dict[str, float] = {}
        bar = tqdm(loader, total=len(batches), desc=f"epoch {epoch + 1}/{tc.epochs}", disable=not progress,
                   mininterval=10)
        for batch in bar:
            for group in opt.param_groups:
                group["lr"] = tc.lr * lr_factor(step, tc.warmup_steps, total_steps)
            loss, parts = model(to_device(batch, device))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), tc.grad_clip)
            opt.step()
            step += 1
            sums["loss"] = sums.get("loss", 0.0) + float(loss.detach())
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + float(v)
            if progress:
                bar.set_postfix(loss=f"{float(loss.detach()):.3f}", refresh=False)
        means = {k: v / len(batches) for k, v in sums.items()}
        validate = (epoch + 1) % tc.val_every_epochs == 0 or epoch + 1 == tc.epochs
        if main_rank:
            metrics = evaluate(net, val_data, device, cfg.diffusion.denoising_steps, tc.seed) if validate else {}
            row = {"epoch": epoch + 1, "step": step, "lr": opt.param_groups[0]["lr"],
                   "train_loss": means.get("loss"), "train_traj": means.get("traj"),
                   "train_score": means.get("score"), "train_dyn_wta": means.get("dyn_wta"),
                   "train_dyn_all": means.get("dyn_all"), "epoch_s": time.perf_counter() - t_epoch,
                   **{f"val_{k}": v for k, v in metrics.items()}}
            with open(log_path, "a", newline="") as fh:
                csv.writer(fh).writerow(["" if row.get(c) is None else
                                         (f"{row[c]:.6g}" if isinstance(row[c], float) else row[c])
                                         for c in LOG_COLUMNS])
            print(f"epoch {epoch + 1}: " + json.dumps({k: round(v, 4) if isinstance(v, float) else v
                                                       for k, v in row.items()}), flush=True)
            save_checkpoint(out / "checkpoint.pt", "anchdrive", to_dict(cfg), net.state_dict(),
                            static_anchors_xyh=net.static_anchors.cpu(), epoch=epoch, step=step,
                            optimizer=opt.state_dict(), val_metrics=metrics, cv_val_metrics=cv,
                            train_samples=len(train_rows), val_samples=len(val_rows))
        if world > 1:
            dist.barrier()
    if main_rank:
        (out / "val_metrics.json").write_text(json.dumps({"model": metrics, "constant_velocity": cv,
                                                          "val_samples": len(val_rows),
                                                          "train_samples": len(train_rows)}, indent=1))
    if world > 1:
        dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    sys.exit(main())
