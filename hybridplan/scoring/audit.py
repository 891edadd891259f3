"""Audit of recorded human futures: NC = DAC = 1 when tracked by the spec's LQR and when replayed.

A future that fails only when tracked is a tracking failure; one that fails replayed as well is a
map or box failure (the recorded poses themselves leave the lanes or touch an agent). Used by
`benchmarks/bench_scorer.py --human-split` and `scripts/plot_human_failures.py` (docs/scoring.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridplan.scene import Scene
from hybridplan.scoring.config import ScoringConfig, load_scoring_config
from hybridplan.scoring.scorer import EPDMScorer, ScoreTable


def recorded_lateral_accel(scene: Scene) -> float:
    """Largest lateral acceleration of the recorded future between its 0.5 s poses (speed × yaw rate)."""
    ego = scene.ego
    poses = np.vstack([[*ego.history_xy_m[-1], ego.history_heading_rad[-1]], scene.require_truth().ego_future_xyh])
    speed = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) / 0.5
    return float(np.max(np.abs(np.diff(np.unwrap(poses[:, 2])) / 0.5 * speed)))


@dataclass(frozen=True)
class HumanCheck:
    """One human future scored tracked and replayed, and whether a car could drive it at all."""

    tracked: ScoreTable
    replayed: ScoreTable
    plausible: bool
    """Recorded lateral acceleration within the HC bound."""

    @property
    def tracked_ok(self) -> bool:
        return bool(self.tracked.nc[0] == 1 and self.tracked.dac[0] == 1)

    @property
    def replayed_ok(self) -> bool:
        return bool(self.replayed.nc[0] == 1 and self.replayed.dac[0] == 1)


class HumanAudit:
    """`HumanAudit(config).check(scene) -> HumanCheck` (eval mode: reads the ground truth)."""

    def __init__(self, config: ScoringConfig | None = None):
        config = config if isinstance(config, ScoringConfig) else load_scoring_config(config)
        replay = config.model_copy(update={"sim": config.sim.model_copy(update={"tracker": "replay"})})
        self.tracked = EPDMScorer(config, mode="eval", cache_size=1)
        self.replayed = EPDMScorer(replay, mode="eval", cache_size=1)
        self.lat_accel_bound_mps2 = config.history_comfort.lat_accel_mps2

    def check(self, scene: Scene) -> HumanCheck:
        return HumanCheck(self.tracked.score_human(scene), self.replayed.score_human(scene),
                          recorded_lateral_accel(scene) <= self.lat_accel_bound_mps2)
