"""EPDMS scoring: FCL collision checks, map-area flags, metrics, and PDM-Closed reference proposals."""

from hybridplan.scoring.agents import AgentTracks, tracks_from_futures, tracks_from_modes
from hybridplan.scoring.config import ScoringConfig, load_scoring_config
from hybridplan.scoring.forecast import ConstantVelocityForecaster, Forecaster, LaneFollowingForecaster
from hybridplan.scoring.scorer import EPDMScorer, ScoreTable, aggregate, apply_human_filter

__all__ = ["AgentTracks", "ConstantVelocityForecaster", "EPDMScorer", "Forecaster", "LaneFollowingForecaster",
           "ScoreTable", "ScoringConfig", "aggregate", "apply_human_filter", "load_scoring_config",
           "tracks_from_futures", "tracks_from_modes"]
