from pathlib import Path

import numpy as np
import pytest
import torch

from hybridplan.config import load_config, read_yaml
from hybridplan.model import AnchDrivePolicy, Proposals
from hybridplan.model.config import ModelConfig
from hybridplan.model.features import FeatureExtractor, collate
from hybridplan.model.network import AnchDriveNet

TINY_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "model" / "tiny.yaml"


def _tiny(**over) -> ModelConfig:
    return load_config(ModelConfig, TINY_CONFIG, [f"{k}={v}" for k, v in over.items()])


def _batch(cfg, scenes, n):
    fx = FeatureExtractor(cfg.features)
    picked = [scenes[i % len(scenes)] for i in range(n)]
    return collate([fx(s.observation()) for s in picked], [fx.targets(s) for s in picked])


def _net(cfg, scenes):
    torch.manual_seed(0)
    fut = np.stack([s.truth.ego_future_xyh for s in scenes]).astype(np.float32)
    from hybridplan.model.anchors import kmeans_static_anchors
    return AnchDriveNet(cfg, torch.from_numpy(kmeans_static_anchors(fut, cfg.anchors.num_static)))


def test_proposal_shapes_and_sources(scenes):
    cfg = _tiny()
    policy = AnchDrivePolicy.from_config(cfg)
    props = policy.propose(scenes[0].observation())
    assert isinstance(props, Proposals)
    m = cfg.anchors.num_static + 4
    assert props.trajectories_xyh.shape == (m, 8, 3) and props.anchors_xyh.shape == (m, 8, 3)
    assert props.scores.shape == (m,) and np.all((props.scores >= 0) & (props.scores <= 1))
    assert props.anchor_source == ("static",) * cfg.anchors.num_static + ("bev", "objects", "map", "command")
    assert np.allclose(props.anchors_xyh[:cfg.anchors.num_static], policy.static_anchors_xyh)


def test_ablation_switches(scenes):
    static_only = AnchDrivePolicy.from_config(_tiny(**{"anchors.dynamic_heads": "[]"}))
    p = static_only.propose(scenes[0])
    assert p.anchor_source == ("static",) * 4 and static_only.net.dynamic is None
    two = AnchDrivePolicy.from_config(_tiny(**{"anchors.dynamic_heads": "[map, bev]", "anchors.num_static": 6}))
    assert two.propose(scenes[0]).anchor_source == ("static",) * 6 + ("bev", "map")


def test_inference_deterministic(scenes):
    policy = AnchDrivePolicy.from_config(_tiny(), seed=3)
    a = policy.propose(scenes[1])
    b = policy.propose(scenes[1])
    assert np.array_equal(a.trajectories_xyh, b.trajectories_xyh) and np.array_equal(a.scores, b.scores)
    batch = policy.propose_batch([scenes[0], scenes[1]])
    assert np.allclose(batch[1].trajectories_xyh, a.trajectories_xyh, atol=1e-5)
    other = AnchDrivePolicy.from_config(_tiny(), seed=4).propose(scenes[1])
    assert not np.allclose(other.trajectories_xyh, a.trajectories_xyh)
    for steps in range(1, 6):
        p = AnchDrivePolicy.from_config(_tiny(), denoising_steps=steps).propose(scenes[1])
        assert np.all(np.isfinite(p.trajectories_xyh))


def test_masks_hide_padding(scenes):
    cfg = _tiny()
    net = _net(cfg, scenes).eval()
    batch = _batch(cfg, scenes, 2)
    ctx = net.encode(batch)
    assert ctx.objects_pad.shape == (2, 1 + cfg.features.tokens.max_objects)
    assert not ctx.objects_pad[:, 0].any()
    garbage = {k: v.clone() for k, v in batch.items()}
    garbage["objects"][~garbage["objects_mask"]] = 123.0
    garbage["map_points"][~garbage["map_mask"]] = -50.0
    g = torch.Generator().manual_seed(0)
    t1, s1, _ = net.sample(batch, 2, g)
    g = torch.Generator().manual_seed(0)
    t2, s2, _ = net.sample(garbage, 2, g)
    assert torch.allclose(t1, t2, atol=1e-5) and torch.allclose(s1, s2, atol=1e-6)


def test_one_step_lowers_loss(scenes):
    cfg = _tiny()
    net = _net(cfg, scenes)
    batch = _batch(cfg, scenes, 16)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    torch.manual_seed(1)
    before, _ = net(batch)
    opt.zero_grad()
    before.backward()
    opt.step()
    torch.manual_seed(1)
    after, _ = net(batch)
    assert float(after.detach()) < float(before.detach())


def test_overfit_32_samples(scenes):
    cfg = _tiny(**{"diffusion.train_max_t": 1, "diffusion.inference_t": 2, "network.d_model": 32})
    net = _net(cfg, scenes)
    batch = _batch(cfg, scenes, 32)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    torch.manual_seed(0)
    first = None
    for _ in range(300):
        loss, parts = net(batch)
        first = first if first is not None else {k: float(v) for k, v in parts.items()}
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    traj, scores, _ = net.sample(batch, 2, torch.Generator().manual_seed(0))
    top = traj[torch.arange(32), scores.argmax(1)]
    gt = batch["future_xyh"][..., :2]
    ade = float((top[..., :2] - gt).norm(dim=-1).mean())
    t = torch.arange(1, 9) * 0.5
    cv = torch.stack([batch["ego"][:, 15, None] * 10.0 * t, torch.zeros(32, 8)], -1)
    cv_ade = float((cv - gt).norm(dim=-1).mean())
    assert ade < 1.2 and ade < 0.6 * cv_ade, f"top-mode ADE {ade:.2f} m (constant velocity {cv_ade:.2f} m)"
    assert float(parts["dyn_wta"]) < 0.25 * first["dyn_wta"]
    assert float(parts["traj"]) < 0.5 * first["traj"]


def test_shipped_configs_validate():
    root = TINY_CONFIG.parent
    for name in ("anchdrive", "static_anchors", "tiny"):
        cfg = load_config(ModelConfig, root / f"{name}.yaml")
        assert cfg.anchors.num_static + len(cfg.anchors.dynamic_heads) == {"anchdrive": 20, "static_anchors": 16,
                                                                           "tiny": 8}[name]
    assert read_yaml(root / "static_anchors.yaml")["anchors"]["dynamic_heads"] == []


def test_rejects_bad_anchor_shape():
    with pytest.raises(ValueError, match="static anchors"):
        AnchDriveNet(_tiny(), torch.zeros(3, 8, 3))
