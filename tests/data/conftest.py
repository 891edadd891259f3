"""Fixtures of the data tests: the shared SinD folder (beside the CommonRoad one) and small file sets."""

from __future__ import annotations

import pytest

SIND_FILE = "CHN_SIND-8021_150_T-225.cr.xml"
SIND_PAIR = ("CHN_SIND-8021_75_T-150.cr.xml", SIND_FILE)
"""Two consecutive windows of recording 8021."""


@pytest.fixture(scope="session")
def sind_dir(data_dir):
    path = data_dir.parent / "sind"
    if not (path / SIND_FILE).is_file():
        pytest.skip(f"SinD folder {path} not found")
    return path


@pytest.fixture(scope="session")
def sind_record(sind_dir):
    from hybridplan.data import parse_commonroad

    return parse_commonroad(sind_dir / SIND_FILE)


@pytest.fixture(scope="session")
def sind_scenes(sind_dir):
    from hybridplan.data import load_commonroad

    return load_commonroad(sind_dir / SIND_FILE)
