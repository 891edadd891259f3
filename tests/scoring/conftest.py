import pytest

from hybridplan.config import default_data_dir
from hybridplan.scoring import EPDMScorer

REAL_FILES = ("CHN_Sha-4_1_T-1.xml", "USA_US101-19_1_T-1.xml", "DEU_Muc-15_1_T-1.xml", "CHN_Sha-13_1_T-1.xml")


@pytest.fixture(scope="session")
def scorer():
    return EPDMScorer(mode="eval")


@pytest.fixture(scope="session")
def rank_scorer():
    return EPDMScorer(mode="rank")


@pytest.fixture(scope="session")
def real_scenes():
    """Every sample of a few real CommonRoad files (skipped where the shared data is absent)."""
    from hybridplan.data import load_commonroad

    root = default_data_dir()
    files = [root / f for f in REAL_FILES if (root / f).is_file()]
    if not files:
        pytest.skip(f"shared CommonRoad data not found under {root}")
    scenes = []
    for f in files:
        scenes.extend(load_commonroad(f))
    return scenes
