import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from hybridplan.data.cache import SceneCache
from hybridplan.model import AnchDrivePolicy
from hybridplan.model import train as train_mod
from hybridplan.model.anchors import kmeans_static_anchors
from hybridplan.model.ego_mlp import EgoMLPConfig, EgoMLPPolicy, train_ego_mlp

ROOT = Path(__file__).resolve().parents[2]
TINY_CONFIG = ROOT / "configs" / "model" / "tiny.yaml"


def test_train_resume_and_load(tiny_cache, tmp_path, scenes):
    out = tmp_path / "run"
    args = ["--config", str(TINY_CONFIG), "--data", str(tiny_cache), "--out", str(out), "--no-progress",
            "--epochs", "1"]
    assert train_mod.main(args) == 0
    ck = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ck["epoch"] == 0 and set(ck["val_metrics"]) == set(train_mod.VAL_METRICS)
    assert (out / "best.pt").is_file(), "the first validation is the best so far"
    feats = torch.load(next((out / "features").glob("train-*.pt")), weights_only=True)
    speed = feats["ego"][:, 15].numpy() * 10.0
    assert np.allclose(ck["state_dict"]["static_anchors"].numpy(),
                       kmeans_static_anchors(feats["future_xyh"].numpy(), speed, 4, 0))
    targets = list((out / "features").glob("subscores-train-*.pt"))
    assert len(targets) == 1, "sub-score targets are computed once and cached beside the features"
    assert train_mod.main(args[:-1] + ["2", "--resume", str(out / "checkpoint.pt")]) == 0
    with open(out / "train_log.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["epoch"] for r in rows] == ["1", "2"] and float(rows[1]["val_ade_m"]) > 0
    assert float(rows[1]["val_top_is_oracle"]) >= 0 and float(rows[1]["train_subscore"]) > 0
    policy = AnchDrivePolicy.from_checkpoint(out / "checkpoint.pt")
    props = policy.propose(scenes[0].observation())
    assert props.trajectories_xyh.shape == (8, 8, 3)


def test_own_mode_stage_trains_the_head_alone_on_scored_own_modes(tiny_cache, tmp_path):
    """The own-mode stage scores the model's own modes with the project's scorer (the cached targets equal
    the scorer's eval-mode output) and changes the sub-score head alone."""
    from hybridplan.config import load_config
    from hybridplan.model.heads import SUBSCORE_NAMES
    from hybridplan.scoring import EPDMScorer, ScoringConfig

    out = tmp_path / "run"
    args = ["--config", str(TINY_CONFIG), "--data", str(tiny_cache), "--out", str(out), "--no-progress",
            "--epochs", "1", "subscores.own_mode_epochs=3", "subscores.own_mode_lr=3e-3"]
    assert train_mod.main(args) == 0
    with open(out / "own_mode_log.csv") as fh:
        log = list(csv.DictReader(fh))
    assert [r["epoch"] for r in log] == ["0", "1", "2", "3"]
    before = torch.load(out / "checkpoint.pt", weights_only=True)["state_dict"]   # the one epoch, = best before
    after = torch.load(out / "best.pt", weights_only=True)["state_dict"]
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith("subscore_head.") for k in changed)
    combined = [(float(r["val_own_bce"]) + float(r["val_other_bce"])) / 2 for r in log]
    assert min(combined[1:]) < combined[0]
    assert not (out / "own_mode_source.pt").exists()

    own = torch.load(next((out / "features").glob("own-subscores-train-*.pt")), weights_only=True)
    cache = SceneCache(tiny_cache)
    row = cache.split("train")[0]
    scene = cache.scene(row)
    policy = AnchDrivePolicy.from_checkpoint(out / "checkpoint.pt")
    props = policy.propose(scene.observation())
    table = EPDMScorer(load_config(ScoringConfig, ROOT / "configs" / "scoring.yaml"), "eval").score(
        scene, props.trajectories_xyh)
    np.testing.assert_allclose(own["own_xy"][0].numpy(), props.trajectories_xyh[..., :2], atol=1e-4)
    expected = np.stack([table.metric(n.lower()) for n in SUBSCORE_NAMES], -1)
    np.testing.assert_allclose(own["own_scores"][0].numpy(), expected, atol=1e-6)


def test_forecast_stage_trains_the_forecast_head_alone_about_the_rule(tiny_cache, tmp_path, scenes):
    """With a lane-following base the rule forecasts are cached beside the features (the extractor's
    own output at the pose times), and the forecast stage changes the forecast head alone and keeps
    the epoch with the lowest val forecast loss."""
    from hybridplan.model.features import POSE_STEPS, RULE_KEY, FeatureExtractor
    from hybridplan.config import load_config
    from hybridplan.model.config import ModelConfig

    out = tmp_path / "run"
    over = ["forecast.base=lane_following", "forecast.head_epochs=2", "forecast.head_lr=3e-3"]
    args = ["--config", str(TINY_CONFIG), "--data", str(tiny_cache), "--out", str(out), "--no-progress",
            "--epochs", "1", *over]
    assert train_mod.main(args) == 0
    with open(out / "forecast_log.csv") as fh:
        log = list(csv.DictReader(fh))
    assert [r["epoch"] for r in log] == ["1", "2"]
    before = torch.load(out / "checkpoint.pt", weights_only=True)["state_dict"]
    best = torch.load(out / "best.pt", weights_only=True)
    changed = {k for k in before if not torch.equal(before[k], best["state_dict"][k])}
    assert changed and all(k.startswith("forecaster.") for k in changed)
    assert best["forecast_val_loss"] == pytest.approx(min(float(r["val_forecast"]) for r in log), rel=1e-5)

    rule = torch.load(next((out / "features").glob("rule-train-*.pt")), weights_only=True)[RULE_KEY]
    cache = SceneCache(tiny_cache)
    fx = FeatureExtractor(load_config(ModelConfig, TINY_CONFIG, over).features)
    scene = cache.scene(cache.split("train")[0]).observation()
    np.testing.assert_allclose(rule[0].numpy(), fx.rule_forecasts(scene)[:, POSE_STEPS])
    props = AnchDrivePolicy.from_checkpoint(out / "best.pt").propose(scenes[0].observation())
    assert props.forecast is not None and np.all(np.isfinite(props.forecast.xy_m))


def test_early_stopping_keeps_the_best(tiny_cache, tmp_path):
    """With patience 1 and a learning rate that wrecks the model after the first epoch, training stops
    early and best.pt holds the first epoch."""
    out = tmp_path / "run"
    args = ["--config", str(TINY_CONFIG), "--data", str(tiny_cache), "--out", str(out), "--no-progress",
            "--epochs", "6", "train.patience=1", "train.lr=30", "train.warmup_steps=0", "subscores.enabled=false",
            "train.early_stop_metric=ade_m"]
    assert train_mod.main(args) == 0
    with open(out / "train_log.csv") as fh:
        rows = list(csv.DictReader(fh))
    ade = [float(r["val_ade_m"]) for r in rows]
    best = torch.load(out / "best.pt", weights_only=True)
    assert len(rows) < 6 and best["epoch"] == int(np.argmin(ade))
    assert best["val_metrics"]["ade_m"] == pytest.approx(min(ade), rel=1e-4)


def test_train_reports_bad_input(tiny_cache, tmp_path, capsys):
    rc = train_mod.main(["--config", str(TINY_CONFIG), "--data", str(tiny_cache), "--out", str(tmp_path),
                         "network.d_model=-1"])
    assert rc == 2 and "network.d_model" in capsys.readouterr().err
    rc = train_mod.main(["--config", str(TINY_CONFIG), "--data", str(tmp_path / "nope"), "--out", str(tmp_path)])
    assert rc == 2


def test_ego_mlp_trains_and_loads(tiny_cache, tmp_path, scenes):
    cfg = EgoMLPConfig(hidden=32, layers=2, epochs=30, batch_size=8, workers=1)
    metrics = train_ego_mlp(tiny_cache, tmp_path / "ego.pt", cfg)
    assert metrics["ade_m"] > 0
    policy = EgoMLPPolicy.from_checkpoint(tmp_path / "ego.pt")
    plan = policy.plan(scenes[0].observation())
    assert plan.shape == (8, 3) and np.all(np.isfinite(plan))
    fresh = EgoMLPPolicy.from_config({"hidden": 32, "layers": 2})
    assert fresh.plan_batch(scenes[:3]).shape == (3, 8, 3)


@pytest.mark.ddp
def test_ddp_two_processes_gloo(tiny_cache, tmp_path):
    out = tmp_path / "ddp"
    env = dict(os.environ, CUDA_VISIBLE_DEVICES="", OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "hybridplan.model.train", "--config", str(TINY_CONFIG), "--data", str(tiny_cache),
           "--out", str(out), "--no-progress", "--epochs", "1", "train.batch_size=4",
           "forecast.base=lane_following"]  # rank 0 builds the rule forecasts, the other rank loads them
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "world 2" in proc.stdout
    ck = torch.load(out / "checkpoint.pt", weights_only=True)
    n_train = len(SceneCache(tiny_cache).split("train"))
    assert ck["step"] == (n_train // 2) // 4
