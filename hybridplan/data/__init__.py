"""Data: CommonRoad loading (2018b and 2020a), the dataset cache and splits, and synthetic test scenes."""

from hybridplan.data.commonroad import load_commonroad, parse_commonroad, spread_scenes
from hybridplan.data.config import DataConfig
from hybridplan.data.record import DataError, LoadReport, ScenarioRecord, SceneList, map_name_of
from hybridplan.data.samples import build_scene, previous_scene, red_or_yellow_ahead
from hybridplan.data.source import DataWarning

__all__ = ["DataConfig", "DataError", "DataWarning", "LoadReport", "ScenarioRecord", "SceneList", "build_scene",
           "load_commonroad", "map_name_of", "parse_commonroad", "previous_scene", "red_or_yellow_ahead",
           "spread_scenes"]
