"""Data: CommonRoad loading, the dataset cache and splits, and synthetic test scenes."""

from hybridplan.data.commonroad import (DataError, LoadReport, ScenarioRecord, SceneList, build_scene,
                                        load_commonroad, map_name_of, parse_commonroad, previous_scene)
from hybridplan.data.config import DataConfig

__all__ = ["DataConfig", "DataError", "LoadReport", "ScenarioRecord", "SceneList", "build_scene",
           "load_commonroad", "map_name_of", "parse_commonroad", "previous_scene"]
