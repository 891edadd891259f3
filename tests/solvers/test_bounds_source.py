"""One source of comfort bounds: the scoring YAML, its schema and `ComfortBounds` agree, and the
planner hands its smoother the bounds of the scoring config it ranks with."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import yaml

from solvers import ComfortBounds

REPO = Path(__file__).resolve().parents[2]


def test_scoring_yaml_schema_and_solver_defaults_agree():
    from hybridplan.scoring.config import HistoryComfortConfig

    shipped = yaml.safe_load((REPO / "configs" / "scoring.yaml").read_text())["history_comfort"]
    assert shipped == asdict(ComfortBounds()) == HistoryComfortConfig().model_dump()


def test_a_planner_passes_its_scoring_bounds_to_the_smoother(tmp_path):
    from hybridplan.planner import HybridPlanner

    scoring = yaml.safe_load((REPO / "configs" / "scoring.yaml").read_text())
    scoring["history_comfort"].update(lat_accel_mps2=3.3, yaw_rate_radps=0.5, lon_accel_min_mps2=-2.5)
    path = tmp_path / "scoring.yaml"
    path.write_text(yaml.safe_dump(scoring))
    planner = HybridPlanner.from_config(overrides=["model.enabled=false", f"scorer.config={path}"])
    bounds = planner.smoother.bounds
    assert (bounds.lat_accel_mps2, bounds.yaw_rate_radps, bounds.lon_accel_min_mps2) == (3.3, 0.5, -2.5)
    assert bounds == ComfortBounds(**planner.scorer.config.history_comfort.model_dump())
    # the QP's rows are built on those bounds (times the smoother's own margin)
    margin = planner.smoother.config.comfort_margin
    assert planner.smoother.margin_bounds.lat_accel_mps2 == 3.3 * margin
