"""Sub-score targets for the learned scorer head, computed once by the project's own EPDMS scorer.

For every sample a fixed candidate set is scored in eval mode against the recorded futures (the
Hydra-MDP / GTRS recipe): a vocabulary of `SubScoreConfig.vocabulary` residual k-means trajectories at the
sample's t0 speed, the 15 PDM-Closed proposals the planner ranks (rank-mode context, from the
observation) and the human future. Targets are the raw eval-mode NC, DAC, DDC, TLC, EP, TTC,
LK and HC (no human filter). They are written to one tensor file per split, keyed like the
feature files, and reused.

The head is used on the model's own candidates, which that set does not hold: trained on it alone,
it was over-confident on the model's dynamic modes. `build_own_mode_targets` scores a trained
model's own modes (as it samples them at inference, seeded per scene) the same way, for a second,
head-only training stage (`SubScoreConfig.own_mode_epochs`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import torch

from hybridplan.config import load_config, to_dict
from hybridplan.data.cache import SampleRow, SceneCache
from hybridplan.model.basis import TrajectoryBasis
from hybridplan.model.heads import SUBSCORE_NAMES
from hybridplan.model.tensor_cache import cached_tensors

TARGET_CACHE_VERSION = 1
PDM_PROPOSALS = 15

_worker: dict = {}
_BASIS = TrajectoryBasis()


def vocabulary_poses(vocabulary: np.ndarray, speed_mps: float) -> np.ndarray:
    """The vocabulary's residual coefficients (V, 4, 2) as (x, y, heading) poses (V, 8, 3) at one t0 speed."""
    coeffs = torch.as_tensor(vocabulary, dtype=torch.float32)
    return _BASIS.poses(coeffs, torch.full((len(coeffs),), float(speed_mps))).numpy().astype(np.float64)


def _init(cache_root: str, scoring_config: str | None, vocabulary: np.ndarray, pool_process: bool = True) -> None:
    from hybridplan.scoring import EPDMScorer, ScoringConfig

    if pool_process:
        torch.set_num_threads(1)
    cfg = load_config(ScoringConfig, scoring_config)
    _worker.update(cache=SceneCache(cache_root), eval=EPDMScorer(cfg, "eval"), rank=EPDMScorer(cfg, "rank"),
                   vocabulary=vocabulary)


def _score(rows: list[SampleRow]) -> dict[str, np.ndarray]:
    cache, ev, rank, vocab = _worker["cache"], _worker["eval"], _worker["rank"], _worker["vocabulary"]
    size = len(vocab) + PDM_PROPOSALS + 1
    xy = np.zeros((len(rows), size, 8, 2), np.float32)
    scores = np.zeros((len(rows), size, len(SUBSCORE_NAMES)), np.float32)
    mask = np.zeros((len(rows), size), bool)
    for i, row in enumerate(rows):
        scene = cache.scene(row)
        pdm = rank.context(scene.observation()).proposals.poses_xyh[:PDM_PROPOSALS]
        cands = np.concatenate([vocabulary_poses(vocab, max(0.0, scene.ego.speed_mps)), pdm,
                                scene.require_truth().ego_future_xyh[None]])
        table = ev.score(scene, cands)
        n = len(cands)
        xy[i, :n] = cands[..., :2]
        scores[i, :n] = np.stack([table.metric(m.lower()) for m in SUBSCORE_NAMES], axis=-1)
        mask[i, :n] = table.valid
    return {"cand_xy": xy, "cand_scores": scores, "cand_mask": mask}


def _init_own(cache_root: str, scoring_config: str | None, checkpoint: str, pool_process: bool = True) -> None:
    from hybridplan.model.policy import AnchDrivePolicy

    _init(cache_root, scoring_config, np.zeros((0, 4, 2), np.float32), pool_process)
    _worker["policy"] = AnchDrivePolicy.from_checkpoint(checkpoint)


def _score_own(rows: list[SampleRow]) -> dict[str, np.ndarray]:
    cache, ev, policy = _worker["cache"], _worker["eval"], _worker["policy"]
    scenes = [cache.scene(row) for row in rows]
    props = policy.propose_batch([s.observation() for s in scenes])
    m = len(policy.net.anchor_sources)
    xy = np.zeros((len(rows), m, 8, 2), np.float32)
    scores = np.zeros((len(rows), m, len(SUBSCORE_NAMES)), np.float32)
    mask = np.zeros((len(rows), m), bool)
    for i, (scene, p) in enumerate(zip(scenes, props)):
        table = ev.score(scene, p.trajectories_xyh)
        xy[i] = p.trajectories_xyh[..., :2]
        scores[i] = np.stack([table.metric(name.lower()) for name in SUBSCORE_NAMES], axis=-1)
        mask[i] = table.valid
    return {"own_xy": xy, "own_scores": scores, "own_mask": mask}


def own_target_cache_path(out_dir: Path, split: str, rows: list[SampleRow], checkpoint: Path,
                          scoring_config: str | None) -> Path:
    """Keyed by the checkpoint's bytes, the scoring config and the rows."""
    from hybridplan.scoring import ScoringConfig

    cfg = to_dict(load_config(ScoringConfig, scoring_config))
    key = json.dumps([TARGET_CACHE_VERSION, cfg, hashlib.sha1(Path(checkpoint).read_bytes()).hexdigest(),
                      [(r.stem, r.ego_id, r.t0_step) for r in rows]])
    return out_dir / f"own-subscores-{split}-{len(rows)}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.pt"


def build_own_mode_targets(cache: SceneCache, rows: list[SampleRow], checkpoint: Path, path: Path, workers: int,
                           scoring_config: str | None = None, progress: bool = True,
                           desc: str = "own-mode sub-score targets") -> dict[str, torch.Tensor]:
    """Eval-mode sub-scores of the checkpoint's own modes on every row (`own_xy` (N, M, 8, 2),
    `own_scores` (N, M, 8), `own_mask` (N, M)), in parallel, cached at `path`."""
    return cached_tensors(path, rows, 64, _score_own, _init_own, (str(cache.root), scoring_config, str(checkpoint)),
                          workers, progress, desc)


def target_cache_path(out_dir: Path, split: str, rows: list[SampleRow], vocabulary: np.ndarray,
                      scoring_config: str | None) -> Path:
    from hybridplan.scoring import ScoringConfig

    cfg = to_dict(load_config(ScoringConfig, scoring_config))
    key = json.dumps([TARGET_CACHE_VERSION, cfg, np.round(vocabulary, 4).tolist(),
                      [(r.stem, r.ego_id, r.t0_step) for r in rows]])
    return out_dir / f"subscores-{split}-{len(rows)}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.pt"


def build_subscore_targets(cache: SceneCache, rows: list[SampleRow], vocabulary: np.ndarray, path: Path,
                           workers: int, scoring_config: str | None = None, progress: bool = True,
                           desc: str = "sub-score targets") -> dict[str, torch.Tensor]:
    """Score the candidate set of every row (in parallel) into one tensor file; reuse it if present."""
    return cached_tensors(path, rows, 64, _score, _init, (str(cache.root), scoring_config, vocabulary), workers,
                          progress, desc)
