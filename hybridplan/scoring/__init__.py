"""EPDMS scoring: FCL collision checks, map-area flags, metrics, and PDM-Closed reference proposals."""

from hybridplan.scoring.agents import AgentTracks, ConstantVelocityForecaster, Forecaster, tracks_from_futures
from hybridplan.scoring.config import ScoringConfig, load_scoring_config
from hybridplan.scoring.scorer import EPDMScorer, ScoreTable, aggregate, apply_human_filter

__all__ = ["AgentTracks", "ConstantVelocityForecaster", "EPDMScorer", "Forecaster", "ScoreTable", "ScoringConfig",
           "aggregate", "apply_human_filter", "load_scoring_config", "tracks_from_futures"]
