"""Shared fixtures: a few real scenes and a tiny dataset cache built from one small CommonRoad file."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from hybridplan.config import default_data_dir
from hybridplan.data import load_commonroad
from hybridplan.data.cache import build_cache

SMALL_FILE = "DEU_Muc-11_1_T-1.xml"
TINY_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "model" / "tiny.yaml"


def pytest_configure(config):
    config.addinivalue_line("markers", "ddp: multi-process torchrun test (about 20-40 s)")


@pytest.fixture(scope="session")
def data_file() -> Path:
    path = default_data_dir() / SMALL_FILE
    if not path.is_file():
        pytest.skip(f"shared data file {SMALL_FILE} not found under {default_data_dir()}")
    return path


@pytest.fixture(scope="session")
def scenes(data_file):
    return list(load_commonroad(data_file))


@pytest.fixture(scope="session")
def tiny_cache(data_file, tmp_path_factory) -> Path:
    """A cache of one file whose samples are re-split 2:1 into train and val (one map has no val)."""
    root = tmp_path_factory.mktemp("cache")
    build_cache(data_file, root, workers=1, progress=False)
    with open(root / "samples.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for i, row in enumerate(rows):
        row["split"] = "val" if i % 3 == 2 else "train"
    with open(root / "samples.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return root


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    """Tiny models run fastest on one thread, and the suite must not starve other work."""
    import torch
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
