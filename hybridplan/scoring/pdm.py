"""`PDMClosedPlanner`: the rule-based baseline and fallback planner (PDM-Closed-like).

It reads only `scene.observation()`: the route from the command, lane-following forecasts (constant velocity off-lane),
15 IDM proposals (3 lateral offsets × 5 target speeds) that stop at the stop lines of red lights
on the route (the t0 states; yellow where it can still stop), each tracked and scored by the
rank-mode EPDMS scorer; the best-scoring proposal is returned.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from hybridplan.scene import Scene
from hybridplan.scoring.config import ScoringConfig, load_scoring_config
from hybridplan.scoring.proposals import ReferenceProposals
from hybridplan.scoring.scorer import EPDMScorer, ScoreTable


@dataclass(frozen=True)
class PDMPlan:
    """The chosen plan (8, 3), its index among the proposals, and their rank-mode scores."""

    poses_xyh: np.ndarray
    index: int
    proposals: ReferenceProposals
    table: ScoreTable


class PDMClosedPlanner:
    """`PDMClosedPlanner(config).plan(scene) -> (8, 3)` box-centre poses in the ego frame."""

    def __init__(self, config: ScoringConfig | str | Path | Mapping | None = None):
        self.config = config if isinstance(config, ScoringConfig) else load_scoring_config(config)
        self.scorer = EPDMScorer(self.config, mode="rank")

    def plan_with_details(self, scene: Scene) -> PDMPlan:
        obs = scene.observation()
        proposals = self.scorer.context(obs).proposals
        table = self.scorer.score(obs, proposals.poses_xyh)
        best = table.best()
        return PDMPlan(proposals.poses_xyh[best].copy(), best, proposals, table)

    def plan(self, scene: Scene) -> np.ndarray:
        return self.plan_with_details(scene).poses_xyh
