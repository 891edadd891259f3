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
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from hybridplan.config import ConfigError, load_config, to_dict
from hybridplan.data.cache import SampleRow, SceneCache
from hybridplan.data.commonroad import DataError
from hybridplan.model.anchors import coefficient_scale, kmeans_static_anchors
from hybridplan.model.checkpoint import CheckpointError, load_checkpoint, load_state, save_checkpoint
from hybridplan.model.config import FeatureConfig, ModelConfig
from hybridplan.model.features import FEATURE_KEYS, POSE_STEPS, RULE_KEY, TARGET_KEYS, FeatureExtractor, mirror_batch
from hybridplan.model.metrics import constant_velocity_plan, forecast_metrics, jerk_proxy, plan_metrics
from hybridplan.model.network import EGO_SPEED_INDEX, AnchDriveNet, draw_candidates
from hybridplan.model.targets import (build_own_mode_targets, build_subscore_targets, own_target_cache_path,
                                     target_cache_path)
from hybridplan.model.tensor_cache import cached_tensors

FEATURE_CACHE_VERSION = 2
VAL_METRICS = ("ade_m", "fde_m", "min_fde_m", "collision_rate", "top_is_oracle", "jerk_proxy_top",
               "forecast_min_ade_m", "subscore_bce")
LOG_COLUMNS = ["epoch", "step", "lr", "train_loss", "train_traj", "train_score", "train_dyn_wta", "train_dyn_all",
               "train_forecast", "train_subscore", *[f"val_{m}" for m in VAL_METRICS], "epoch_s"]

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


def _extract_rule(rows: list[SampleRow]) -> dict[str, np.ndarray]:
    cache, fx = _worker["cache"], _worker["fx"]
    return {RULE_KEY: np.stack([fx.rule_forecasts(cache.scene(row).observation())[:, POSE_STEPS] for row in rows])}


def rule_forecasts(cache: SceneCache, rows: list[SampleRow], config: FeatureConfig, features_dir: Path, split: str,
                   workers: int, progress: bool = True) -> dict[str, torch.Tensor]:
    """The object slots' lane-following forecasts at the pose times (`RULE_KEY`) of `rows`, built once
    (in parallel) into a tensor file beside the features and reused."""
    path = feature_cache_path(features_dir, f"rule-{split}", rows, config)
    return cached_tensors(path, rows, 128, _extract_rule, _init_worker, (str(cache.root), to_dict(config)), workers,
                          progress, f"{split} rule forecasts")


def feature_cache_path(features_dir: Path, split: str, rows: list[SampleRow], config: FeatureConfig) -> Path:
    key = json.dumps([FEATURE_CACHE_VERSION, to_dict(config), [(r.stem, r.ego_id, r.t0_step) for r in rows]])
    return features_dir / f"{split}-{len(rows)}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.pt"


def build_features(cache: SceneCache, rows: list[SampleRow], config: FeatureConfig, path: Path, workers: int,
                   progress: bool = True, desc: str = "features") -> dict[str, torch.Tensor]:
    """Extract features and targets of `rows` (in parallel) into one tensor file; reuse it if present."""
    return cached_tensors(path, rows, 128, _extract, _init_worker, (str(cache.root), to_dict(config)), workers,
                          progress, desc)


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
    """Val figures of the top mode (chosen as the model chooses it): ADE, FDE at 4 s, collision rate,
    jerk proxy, how often it is the oracle mode (the mode closest to the human future); min-over-modes
    FDE; the forecasts' min-over-modes ADE; the sub-score head's cross-entropy where targets exist."""
    from hybridplan.model.heads import subscore_loss

    was_training = net.training
    net.eval()
    sums: dict[str, float] = {}
    n = len(data["command"])
    gen = torch.Generator().manual_seed(seed)
    for i in range(0, n, batch_size):
        batch = to_device({k: v[i:i + batch_size] for k, v in data.items()}, device)
        b = len(batch["command"])
        noise = torch.randn((b, len(net.anchor_sources), 4, 2), generator=gen).to(device)
        out = net.sample(batch, steps, noise)
        top = out.selection.argmax(dim=1)
        rows = torch.arange(b, device=device)
        plan = out.poses[rows, top]
        m = plan_metrics(plan, out.poses[..., :2], batch)
        gt = batch["future_xyh"][..., :2]
        oracle = (out.poses[..., :2] - gt[:, None]).norm(dim=-1).mean(-1).argmin(dim=1)
        add = {"ade_m": m["ade_m"].sum(), "fde_m": m["fde_m"].sum(), "min_fde_m": m["min_fde_m"].sum(),
               "collision_rate": m["collision"].float().sum(), "top_is_oracle": (top == oracle).float().sum(),
               "jerk_sq": (jerk_proxy(plan[..., :2], reduce=False) ** 2).sum()}
        if out.forecast is not None:
            f = forecast_metrics(out.forecast.xy_m, out.forecast.probs, batch["agent_boxes"], batch["objects_mask"])
            add["forecast_ade_sum"], add["forecast_count"] = f["min_ade_sum"], f["count"]
        if out.subscores is not None and "cand_xy" in batch:
            logits = net.subscore_logits(out.context, batch["cand_xy"])
            add["subscore_bce"] = subscore_loss(logits, batch["cand_scores"], batch["cand_mask"].float()) * b
        for k, v in add.items():
            sums[k] = sums.get(k, 0.0) + float(v)
    net.train(was_training)
    out_m = {k: sums[k] / max(n, 1) for k in ("ade_m", "fde_m", "min_fde_m", "collision_rate", "top_is_oracle")}
    out_m["jerk_proxy_top"] = math.sqrt(sums["jerk_sq"] / max(n, 1) / 6)
    if "forecast_count" in sums:
        out_m["forecast_min_ade_m"] = sums["forecast_ade_sum"] / max(sums["forecast_count"], 1.0)
    if "subscore_bce" in sums:
        out_m["subscore_bce"] = sums["subscore_bce"] / max(n, 1)
    return out_m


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
    p.add_argument("--out", default="runs/anchdrive", help="output folder: checkpoint.pt, best.pt, train_log.csv")
    p.add_argument("--resume", help="checkpoint to resume from (its anchors, scale and state)")
    p.add_argument("--epochs", type=int, help="override train.epochs")
    p.add_argument("--max-samples", type=int, help="override train.max_samples")
    p.add_argument("--features", help="feature and sub-score target cache folder (default OUT/features)")
    p.add_argument("--scoring-config", help="scoring config for the sub-score targets (default configs/scoring.yaml)")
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


class _Dist:
    """The process group of a torchrun launch (world 1 without one)."""

    def __init__(self):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.cuda = torch.cuda.is_available()
        if self.world > 1:
            dist.init_process_group(backend="nccl" if self.cuda else "gloo")
        self.device = torch.device(f"cuda:{self.local_rank}" if self.cuda else "cpu")
        if self.cuda:
            torch.cuda.set_device(self.device)
        self.main = self.rank == 0

    def barrier(self) -> None:
        if self.world > 1:
            dist.barrier()

    def close(self) -> None:
        if self.world > 1:
            dist.destroy_process_group()


def _config(args: argparse.Namespace) -> ModelConfig:
    overrides = list(args.overrides)
    if args.epochs is not None:
        overrides.append(f"train.epochs={args.epochs}")
    if args.max_samples is not None:
        overrides.append(f"train.max_samples={args.max_samples}")
    return load_config(ModelConfig, args.config, overrides)


def _anchors(cfg: ModelConfig, train_data: dict[str, torch.Tensor], resume: dict | None):
    """Static anchors (K, 4, 2), the coefficient scale (4, 2) and the sub-score vocabulary (V, 4, 2):
    from the resumed checkpoint, else from the training split's human futures."""
    future = train_data["future_xyh"].numpy()
    speed = np.maximum(train_data["ego"][:, EGO_SPEED_INDEX].numpy() * 10.0, 0.0)
    vocabulary = kmeans_static_anchors(future, speed, cfg.subscores.vocabulary, cfg.anchors.kmeans_seed)
    if resume is not None:
        anchors, scale = resume["state_dict"]["static_anchors"], resume["state_dict"]["norm.scale"]
        if anchors.shape[0] != cfg.anchors.num_static:
            raise CheckpointError(f"resume: {anchors.shape[0]} static anchors, config asks for {cfg.anchors.num_static}")
        return anchors, scale, vocabulary
    anchors = kmeans_static_anchors(future, speed, cfg.anchors.num_static, cfg.anchors.kmeans_seed)
    scale = coefficient_scale(anchors, cfg.norm.margin)
    return torch.from_numpy(anchors), torch.from_numpy(scale), vocabulary


def _prepare_data(args, cfg: ModelConfig, d: _Dist, progress: bool):
    """Feature (and, with the sub-score head, target) tensors of the train and val rows, built by rank 0."""
    tc = cfg.train
    features_dir = Path(args.features) if args.features else Path(args.out) / "features"
    cache = SceneCache(args.data)
    train_rows = _select_rows(cache.split("train"), tc.max_samples, tc.seed)
    val_rows = _select_rows(cache.split("val"), tc.max_val_samples, tc.seed)
    if not train_rows or not val_rows:
        raise DataError(f"{args.data}: {len(train_rows)} train and {len(val_rows)} val samples; both are needed")
    paths = {split: feature_cache_path(features_dir, split, rows, cfg.features)
             for split, rows in (("train", train_rows), ("val", val_rows))}
    data = {}
    rule = cfg.forecast.enabled and cfg.forecast.base == "lane_following"
    if d.main:
        for split, rows in (("train", train_rows), ("val", val_rows)):
            data[split] = build_features(cache, rows, cfg.features, paths[split], tc.feature_workers, progress,
                                         f"{split} features")
            if rule:
                data[split].update(rule_forecasts(cache, rows, cfg.features, features_dir, split, tc.feature_workers,
                                                  progress))
    d.barrier()
    if not d.main:
        data["train"] = torch.load(paths["train"], weights_only=True)
        if rule:
            data["train"].update(rule_forecasts(cache, train_rows, cfg.features, features_dir, "train", 1, False))
    return cache, features_dir, train_rows, val_rows, data


def _add_subscore_targets(args, cfg, d: _Dist, cache, features_dir, rows_by_split, data, vocabulary, progress):
    """Join the cached sub-score targets to the feature tensors (computed by rank 0 on first use)."""
    paths = {split: target_cache_path(features_dir, split, rows, vocabulary, args.scoring_config)
             for split, rows in rows_by_split.items()}
    if d.main:
        for split, rows in rows_by_split.items():
            data[split].update(build_subscore_targets(cache, rows, vocabulary, paths[split],
                                                      cfg.train.feature_workers, args.scoring_config, progress,
                                                      f"{split} sub-score targets"))
    d.barrier()
    if not d.main:
        data["train"].update(torch.load(paths["train"], weights_only=True))


def _log_row(path: Path, row: dict) -> None:
    with open(path, "a", newline="") as fh:
        csv.writer(fh).writerow(["" if row.get(c) is None else (f"{row[c]:.6g}" if isinstance(row[c], float) else row[c])
                                 for c in LOG_COLUMNS])


def _run(args: argparse.Namespace) -> int:
    cfg = _config(args)
    tc = cfg.train
    d = _Dist()
    torch.set_num_threads(tc.threads or max(1, (os.cpu_count() or 1) // d.world))
    torch.set_flush_denormal(True)
    progress = d.main and not args.no_progress
    out = Path(args.out)
    cache, features_dir, train_rows, val_rows, data = _prepare_data(args, cfg, d, progress)
    resume = load_checkpoint(args.resume, "anchdrive") if args.resume else None
    anchors, scale, vocabulary = _anchors(cfg, data["train"], resume)
    if cfg.subscores.enabled:
        rows = {"train": train_rows, "val": val_rows} if d.main else {"train": train_rows}
        _add_subscore_targets(args, cfg, d, cache, features_dir, rows, data, vocabulary, progress)

    torch.manual_seed(tc.seed)
    net = AnchDriveNet(cfg, anchors, scale).to(d.device)
    opt = torch.optim.AdamW(net.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    start_epoch, step, best, stale = 0, 0, math.inf, 0
    if resume is not None:
        load_state(args.resume, net, resume["state_dict"])
        if "optimizer" in resume:
            opt.load_state_dict(resume["optimizer"])
        start_epoch, step = int(resume.get("epoch", -1)) + 1, int(resume.get("step", 0))
        best, stale = float(resume.get("best", math.inf)), int(resume.get("stale", 0))
    torch.manual_seed(tc.seed * 7919 + d.rank + start_epoch)
    model = torch.nn.parallel.DistributedDataParallel(net, device_ids=[d.local_rank] if d.cuda else None) \
        if d.world > 1 else net

    dataset = BatchDataset(data["train"])
    total_steps = len(epoch_batches(len(dataset), tc.batch_size, tc.seed, 0, d.rank, d.world)) * tc.epochs
    log_path = out / "train_log.csv"
    cv = None
    if d.main:
        out.mkdir(parents=True, exist_ok=True)
        if not (resume is not None and log_path.is_file()):
            with open(log_path, "w", newline="") as fh:
                csv.writer(fh).writerow(LOG_COLUMNS)
        cv = baseline_metrics(data["val"])
        print(f"train {len(train_rows)} samples, val {len(val_rows)}; params "
              f"{sum(p.numel() for p in net.parameters())}; world {d.world}; device {d.device}", flush=True)
        print(f"constant velocity on val: {json.dumps(cv)}", flush=True)
    flip_gen = torch.Generator().manual_seed(tc.seed * 104729 + d.rank)
    metrics: dict[str, float] = {}
    for epoch in range(start_epoch, tc.epochs):
        t_epoch = time.perf_counter()
        means, step = _train_epoch(model, net, opt, dataset, cfg, epoch, step, total_steps, d, flip_gen, progress)
        validate = (epoch + 1) % tc.val_every_epochs == 0 or epoch + 1 == tc.epochs
        stop = False
        if d.main:
            metrics = evaluate(net, data["val"], d.device, cfg.diffusion.denoising_steps, tc.seed) if validate else {}
            row = {"epoch": epoch + 1, "step": step, "lr": opt.param_groups[0]["lr"],
                   **{f"train_{k}": v for k, v in means.items()}, "epoch_s": time.perf_counter() - t_epoch,
                   **{f"val_{k}": v for k, v in metrics.items()}}
            _log_row(log_path, row)
            print(f"epoch {epoch + 1}: " + json.dumps({k: round(v, 4) if isinstance(v, float) else v
                                                       for k, v in row.items()}), flush=True)
            key = f"val_{tc.early_stop_metric}"
            improved = validate and row[key] < best
            if validate:
                best, stale = (row[key], 0) if improved else (best, stale + 1)
            extra = dict(epoch=epoch, step=step, val_metrics=metrics, cv_val_metrics=cv, best=best, stale=stale,
                         train_samples=len(train_rows), val_samples=len(val_rows))
            save_checkpoint(out / "checkpoint.pt", "anchdrive", to_dict(cfg), net.state_dict(),
                            optimizer=opt.state_dict(), **extra)
            if improved:
                save_checkpoint(out / "best.pt", "anchdrive", to_dict(cfg), net.state_dict(), **extra)
                (out / "val_metrics.json").write_text(json.dumps(
                    {"model": metrics, "epoch": epoch + 1, "constant_velocity": cv, "val_samples": len(val_rows),
                     "train_samples": len(train_rows)}, indent=1))
            stop = tc.patience is not None and stale >= tc.patience
            if stop:
                print(f"early stop after epoch {epoch + 1}: {key} has not improved for {stale} "
                      f"validations (best {best:.4f})", flush=True)
        if d.world > 1:
            flag = torch.tensor([int(stop)], device=d.device)
            dist.broadcast(flag, 0)
            stop = bool(flag.item())
        if stop:
            break
    d.close()
    if d.main and cfg.forecast.enabled and cfg.forecast.head_epochs > 0:
        _forecast_stage(args, cfg, net, data, progress)
    if d.main and cfg.subscores.enabled and cfg.subscores.own_mode_epochs > 0:
        _own_mode_stage(args, cfg, net, data, cache, features_dir, {"train": train_rows, "val": val_rows}, progress)
    return 0


def _forecast_stage(args, cfg: ModelConfig, net: AnchDriveNet, data, progress: bool) -> None:
    """Head-only training of the agent forecasts (`ForecastConfig.head_epochs`): the best weights so far
    encode every scene with the rest of the model frozen, the forecast head is re-initialised (seeded)
    and trains alone on the forecast loss (AdamW, `head_lr` with cosine decay to 0 over the stage,
    mirroring as in the main epochs); the epoch with the lowest val forecast loss replaces `best.pt`
    (the sub-score head, which reads the forecasts, is retrained after it by the own-mode stage).
    Log: `forecast_log.csv`."""
    from hybridplan.model.heads import forecast_loss

    out, fc, tc = Path(args.out), cfg.forecast, cfg.train
    best_path = out / "best.pt"
    source = best_path if best_path.is_file() else Path(args.resume) if args.resume else None  # after --resume alone
    old = torch.load(source, map_location="cpu", weights_only=True) if source is not None else {}
    if old:
        load_state(source, net, old["state_dict"])
    net = net.cpu()
    head = net.forecaster
    torch.manual_seed(tc.seed * 7919 + 2)
    for module in head.modules():
        if isinstance(module, torch.nn.Linear):
            module.reset_parameters()

    def loss_of(batch) -> torch.Tensor:
        with torch.no_grad():
            tokens = net.encode(batch).objects[:, 1:]
        forecast = head(tokens, batch["objects"], net.basis, net.norm.scale, batch.get(RULE_KEY))
        return forecast_loss(forecast, batch["agent_boxes"], batch["objects_mask"], fc.median_weight)

    @torch.no_grad()
    def val_loss() -> float:
        net.eval()
        n, total = len(data["val"]["command"]), 0.0
        for i in range(0, n, 256):
            batch = {k: v[i:i + 256] for k, v in data["val"].items()}
            total += float(loss_of(batch)) * len(batch["command"])
        return total / n

    opt = _head_only(net, head, fc.head_lr, tc.weight_decay)
    log_path = out / "forecast_log.csv"
    out.mkdir(parents=True, exist_ok=True)
    with open(log_path, "w", newline="") as fh:
        csv.writer(fh).writerow(["epoch", "train_forecast", "val_forecast", "epoch_s"])
    best, best_state = math.inf, None
    dataset = BatchDataset(data["train"])
    total_steps = len(epoch_batches(len(dataset), tc.batch_size, tc.seed + 2, 0, 0, 1)) * fc.head_epochs
    for epoch, train, seconds in _head_epochs(net, head, opt, dataset, tc, fc.head_epochs, 2, "forecast", loss_of,
                                              progress, lambda step: fc.head_lr * lr_factor(step, 0, total_steps)):
        v = val_loss()
        with open(log_path, "a", newline="") as fh:
            csv.writer(fh).writerow([epoch, f"{train:.6g}", f"{v:.6g}", f"{seconds:.1f}"])
        print(f"forecast epoch {epoch}: train {train:.4f} val {v:.4f}", flush=True)
        if v < best:
            best, best_state = v, {k: w.clone() for k, w in net.state_dict().items()}
    for p in net.parameters():
        p.requires_grad_(True)
    net.load_state_dict(best_state)
    metrics = evaluate(net, data["val"], torch.device("cpu"), cfg.diffusion.denoising_steps, tc.seed)
    save_checkpoint(best_path, "anchdrive", to_dict(cfg), net.state_dict(),
                    **{**_extras(old), "val_metrics": metrics, "forecast_val_loss": best})


def _head_only(net: AnchDriveNet, head: torch.nn.Module, lr: float, weight_decay: float) -> torch.optim.Optimizer:
    """Freeze every parameter of `net` but `head`'s; AdamW on `head`."""
    for p in net.parameters():
        p.requires_grad_(False)
    for p in head.parameters():
        p.requires_grad_(True)
    return torch.optim.AdamW(head.parameters(), lr=lr, weight_decay=weight_decay)


def _head_epochs(net: AnchDriveNet, head: torch.nn.Module, opt: torch.optim.Optimizer, dataset: BatchDataset, tc,
                 epochs: int, seed_offset: int, name: str, loss_of, progress: bool, lr_at=None):
    """Epochs of head-only training (the rest of `net` in eval mode): seeded shuffles and mirroring,
    `loss_of(batch)` per batch, clipped steps, the learning rate `lr_at(step)` where given. Yields
    (epoch from 1, mean train loss, seconds) after each epoch."""
    flip_gen = torch.Generator().manual_seed(tc.seed * 104729 + seed_offset)
    step = 0
    for epoch in range(epochs):
        t = time.perf_counter()
        batches = epoch_batches(len(dataset), tc.batch_size, tc.seed + seed_offset, epoch, 0, 1)
        net.eval()
        head.train()
        total = 0.0
        for idx in tqdm(batches, desc=f"{name} epoch {epoch + 1}/{epochs}", disable=not progress, mininterval=10):
            batch = mirror_batch(dataset[idx], torch.rand(len(idx), generator=flip_gen) < tc.mirror_prob)
            loss = loss_of(batch)
            if lr_at is not None:
                for group in opt.param_groups:
                    group["lr"] = lr_at(step)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(head.parameters(), tc.grad_clip)
            opt.step()
            step += 1
            total += float(loss.detach())
        yield epoch + 1, total / len(batches), time.perf_counter() - t


def _extras(checkpoint: dict) -> dict:
    """A loaded checkpoint's metadata (epoch, metrics, ...), without its format, config and weights."""
    return {k: v for k, v in checkpoint.items()
            if k not in ("format", "format_version", "kind", "config_json", "state_dict", "optimizer")}


def _own_mode_stage(args, cfg: ModelConfig, net: AnchDriveNet, data, cache, features_dir: Path, rows_by_split,
                    progress: bool) -> None:
    """Head-only training on the model's own modes (`SubScoreConfig.own_mode_epochs`): the best weights
    so far sample their modes on every train and val scene, the project's scorer scores them once in
    eval mode, and the sub-score head alone trains on them (every own mode plus `train_candidates` of
    the vocabulary / PDM / human set per sample); the epoch with the lowest val cross-entropy (own
    modes and the other set, averaged) replaces `best.pt`. Log: `own_mode_log.csv`."""
    from hybridplan.model.heads import subscore_loss

    out, sc, tc = Path(args.out), cfg.subscores, cfg.train
    best_path = out / "best.pt"
    old = torch.load(best_path, map_location="cpu", weights_only=True) if best_path.is_file() else {}
    if old:
        load_state(best_path, net, old["state_dict"])
    net = net.cpu()
    source = out / "own_mode_source.pt"
    save_checkpoint(source, "anchdrive", to_dict(cfg), net.state_dict())
    for split, rows in rows_by_split.items():
        path = own_target_cache_path(features_dir, split, rows, source, args.scoring_config)
        own = build_own_mode_targets(cache, rows, source, path, tc.feature_workers, args.scoring_config, progress,
                                     f"{split} own-mode targets")
        data[split]["own_xy"], data[split]["own_scores"], data[split]["own_mask"] = (
            own["own_xy"], own["own_scores"], own["own_mask"])
    m = data["train"]["own_xy"].shape[1]

    def candidates(batch, train: bool):
        """(xy, scores, mask) of the own modes followed by the other set (`train_candidates` drawn when training)."""
        other = {"cand_xy": batch["cand_xy"], "cand_scores": batch["cand_scores"], "cand_mask": batch["cand_mask"]}
        xy, scores, mask = draw_candidates(other, sc.train_candidates) if train else tuple(other.values())
        return (torch.cat([batch["own_xy"], xy], 1), torch.cat([batch["own_scores"], scores], 1),
                torch.cat([batch["own_mask"], mask], 1))

    @torch.no_grad()
    def val_bce() -> dict[str, float]:
        net.eval()
        sums, n = {"own": 0.0, "other": 0.0}, len(data["val"]["command"])
        for i in range(0, n, 256):
            batch = {k: v[i:i + 256] for k, v in data["val"].items()}
            xy, scores, mask = candidates(batch, train=False)
            logits = net.subscore_logits(net.encode(batch), xy)
            b = len(batch["command"])
            sums["own"] += float(subscore_loss(logits[:, :m], scores[:, :m], mask[:, :m].float())) * b
            sums["other"] += float(subscore_loss(logits[:, m:], scores[:, m:], mask[:, m:].float())) * b
        return {k: v / n for k, v in sums.items()}

    head = net.subscore_head
    opt = _head_only(net, head, sc.own_mode_lr, tc.weight_decay)
    log_path = out / "own_mode_log.csv"
    columns = ["epoch", "train_subscore", "val_own_bce", "val_other_bce", "epoch_s"]
    first = val_bce()
    with open(log_path, "w", newline="") as fh:
        csv.writer(fh).writerows([columns, [0, "", f"{first['own']:.6g}", f"{first['other']:.6g}", ""]])
    best, best_state = (first["own"] + first["other"]) / 2, None
    torch.manual_seed(tc.seed * 7919 + 1)

    def loss_of(batch) -> torch.Tensor:
        with torch.no_grad():
            ctx = net.encode(batch)
        xy, scores, mask = candidates(batch, train=True)
        return subscore_loss(net.subscore_logits(ctx, xy), scores, mask.float())

    for epoch, train, seconds in _head_epochs(net, head, opt, BatchDataset(data["train"]), tc, sc.own_mode_epochs, 1,
                                              "own-mode", loss_of, progress):
        v = val_bce()
        with open(log_path, "a", newline="") as fh:
            csv.writer(fh).writerow([epoch, f"{train:.6g}", f"{v['own']:.6g}", f"{v['other']:.6g}",
                                     f"{seconds:.1f}"])
        print(f"own-mode epoch {epoch}: train {train:.4f} val own {v['own']:.4f} other {v['other']:.4f}", flush=True)
        if (v["own"] + v["other"]) / 2 < best:
            best, best_state = (v["own"] + v["other"]) / 2, {k: w.clone() for k, w in net.state_dict().items()}
    source.unlink()
    if best_state is None:
        print("own-mode stage: no epoch lowered the val cross-entropy; best.pt kept", flush=True)
        return
    net.load_state_dict(best_state)
    metrics = evaluate(net, data["val"], torch.device("cpu"), cfg.diffusion.denoising_steps, tc.seed)
    extra = {**_extras(old), "val_metrics": metrics, "own_mode_val_bce": best}
    save_checkpoint(best_path, "anchdrive", to_dict(cfg), net.state_dict(), **extra)
    (out / "val_metrics.json").write_text(json.dumps({"model": metrics, "own_mode_val_bce": best,
                                                      "constant_velocity": extra.get("cv_val_metrics"),
                                                      "val_samples": len(data["val"]["command"]),
                                                      "train_samples": len(data["train"]["command"])}, indent=1))


def _train_epoch(model, net, opt, dataset, cfg: ModelConfig, epoch: int, step: int, total_steps: int, d: _Dist,
                 flip_gen: torch.Generator, progress: bool) -> tuple[dict[str, float], int]:
    """One pass over this rank's shard of the training set; returns the mean loss parts and the step."""
    tc = cfg.train
    batches = epoch_batches(len(dataset), tc.batch_size, tc.seed, epoch, d.rank, d.world)
    loader = torch.utils.data.DataLoader(dataset, batch_size=None, sampler=batches, num_workers=tc.num_workers)
    model.train()
    sums: dict[str, float] = {}
    bar = tqdm(loader, total=len(batches), desc=f"epoch {epoch + 1}/{tc.epochs}", disable=not progress,
               mininterval=10)
    for batch in bar:
        for group in opt.param_groups:
            group["lr"] = tc.lr * lr_factor(step, tc.warmup_steps, total_steps)
        flip = torch.rand(len(batch["command"]), generator=flip_gen) < tc.mirror_prob
        loss, parts = model(to_device(mirror_batch(batch, flip), d.device))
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
    return {k: v / len(batches) for k, v in sums.items()}, step


if __name__ == "__main__":
    sys.exit(main())
