"""Shared fixtures: real human futures from the shared CommonRoad data (skipped when absent)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from solvers import InitialState

REPO = Path(__file__).resolve().parents[2]
FILES = ("USA_US101-10_1_T-1.xml", "USA_Lanker-2_2_T-1.xml", "DEU_Muc-13_1_T-1.xml")
"""Recorded NGSIM highway and urban drivers and a simulated urban scene."""
NOISE_M = 0.3


def _data_folder() -> Path:
    env = os.environ.get("HYBRIDPLAN_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data" / "commonroad"


@pytest.fixture(scope="session")
def human_futures() -> list[tuple[np.ndarray, InitialState]]:
    """(future (8, 3) at 0.5..4.0 s in the ego frame, ego state at t0), 12 scenes per file."""
    folder = _data_folder()
    paths = [folder / name for name in FILES]
    if not all(p.is_file() for p in paths):
        pytest.skip(f"shared CommonRoad data not found in {folder} (set HYBRIDPLAN_DATA)")
    from hybridplan.data import load_commonroad

    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for path in paths:
            scenes = load_commonroad(path)
            rng = np.random.default_rng(len(out))
            for i in sorted(rng.choice(len(scenes), size=min(12, len(scenes)), replace=False)):
                scene = scenes[int(i)]
                ego = InitialState(max(0.0, float(scene.ego.speed_mps)), float(scene.ego.accel_mps2), 0.0)
                out.append((np.array(scene.truth.ego_future_xyh, dtype=np.float64), ego))
    assert len(out) >= 30, "the test files should give at least 30 scenes"
    return out


@pytest.fixture(scope="session")
def noisy_futures(human_futures) -> list[tuple[np.ndarray, np.ndarray, InitialState]]:
    """(clean future, future + N(0, 0.3 m) on x and y, ego state), seed fixed."""
    rng = np.random.default_rng(1)
    out = []
    for clean, ego in human_futures:
        noisy = clean.copy()
        noisy[:, :2] += rng.normal(0.0, NOISE_M, size=(len(clean), 2))
        out.append((clean, noisy, ego))
    return out

