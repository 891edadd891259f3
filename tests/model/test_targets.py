"""Sub-score targets are the project's own eval-mode scorer output on the cached candidate set."""

import numpy as np
import torch

from hybridplan.data.cache import SceneCache
from hybridplan.model.heads import SUBSCORE_NAMES
from hybridplan.model.targets import PDM_PROPOSALS, build_subscore_targets, vocabulary_poses
from hybridplan.scoring import EPDMScorer


def test_targets_equal_the_scorer(tiny_cache, tmp_path):
    cache = SceneCache(tiny_cache)
    rows = cache.split("train")[:3]
    vocabulary = np.zeros((2, 4, 2), np.float32)
    vocabulary[1, 0] = [-6.0, 2.0]
    data = build_subscore_targets(cache, rows, vocabulary, tmp_path / "t.pt", workers=1, progress=False)
    assert data["cand_xy"].shape == (3, 2 + PDM_PROPOSALS + 1, 8, 2)
    again = build_subscore_targets(cache, rows, vocabulary, tmp_path / "t.pt", workers=1, progress=False)
    assert torch.equal(again["cand_scores"], data["cand_scores"]), "read back from the cache file"
    scorer, rank = EPDMScorer(mode="eval"), EPDMScorer(mode="rank")
    for i, row in enumerate(rows):
        scene = cache.scene(row)
        pdm = rank.context(scene.observation()).proposals.poses_xyh
        cands = np.concatenate([vocabulary_poses(vocabulary, max(0.0, scene.ego.speed_mps)), pdm,
                                scene.truth.ego_future_xyh[None]])
        table = scorer.score(scene, cands)
        want = np.stack([table.metric(m.lower()) for m in SUBSCORE_NAMES], -1)
        assert np.allclose(data["cand_scores"][i].numpy(), want, atol=1e-6)
        assert np.allclose(data["cand_xy"][i].numpy(), cands[..., :2], atol=1e-5)
        assert np.allclose(data["cand_xy"][i, 0].numpy(), np.stack([scene.ego.speed_mps * np.arange(1, 9) * 0.5,
                                                                    np.zeros(8)], -1), atol=1e-4)
