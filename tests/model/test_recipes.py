"""The training recipes of `scripts/train_checkpoints.py`: Table 2's rows differ by their dynamic heads alone."""

import importlib.util
from pathlib import Path

import pytest

from hybridplan.config import to_dict
from hybridplan.eval.runner import HEAD_ABLATION
from hybridplan.model import train

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def recipes():
    spec = importlib.util.spec_from_file_location("train_checkpoints", ROOT / "scripts" / "train_checkpoints.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _config(recipes, name: str) -> dict:
    config, overrides, _ = recipes.MODELS[name]
    args = train.parse_args(["--config", str(recipes.CONFIGS / config), "--data", "unused", *overrides])
    return to_dict(train._config(args))


def _without_heads(cfg: dict) -> dict:
    return {**cfg, "name": None, "anchors": {**cfg["anchors"], "dynamic_heads": None}}


def test_table2_rows_share_the_static_anchors_protocol(recipes):
    base = _config(recipes, "static_anchors")
    heads = []
    for name in recipes.ABLATIONS:
        cfg = _config(recipes, name)
        assert _without_heads(cfg) == _without_heads(base), name
        assert cfg["name"] == name
        heads.append(cfg["anchors"]["dynamic_heads"])
    assert heads == [["bev"], ["bev", "objects"], ["bev", "objects", "map"], ["bev", "objects", "map", "command"]]
    anchdrive = _config(recipes, "anchdrive")
    assert anchdrive["forecast"]["head_epochs"] > 0 and base["forecast"]["head_epochs"] == 0


def test_the_head_ablation_table_reads_what_the_recipes_ship(recipes):
    shipped = ["static_anchors.pt"] + [f"{recipes.MODELS[n][2]}/{n}.pt" for n in recipes.ABLATIONS]
    assert [ckpt for _, ckpt in HEAD_ABLATION] == shipped
    assert all((ROOT / "checkpoints" / ckpt).is_file() for ckpt in shipped)
