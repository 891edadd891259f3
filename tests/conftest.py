"""Shared fixtures: the real CommonRoad folder (env HYBRIDPLAN_DATA, default ../shared/data/commonroad)."""

from __future__ import annotations

import pytest

from hybridplan.config import default_data_dir

SMALL_REAL_FILE = "USA_US101-10_1_T-1.xml"


@pytest.fixture(scope="session")
def data_dir():
    path = default_data_dir()
    if not path.is_dir():
        pytest.skip(f"CommonRoad data folder {path} not found (set HYBRIDPLAN_DATA)")
    return path


@pytest.fixture(scope="session")
def real_scenes(data_dir):
    from hybridplan.data import load_commonroad

    return load_commonroad(data_dir / SMALL_REAL_FILE)
