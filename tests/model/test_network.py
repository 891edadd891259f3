from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from hybridplan.config import load_config, read_yaml
from hybridplan.model import AnchDrivePolicy, Proposals
from hybridplan.model.config import ModelConfig
from hybridplan.model.features import FeatureExtractor, collate, mirror_batch
from hybridplan.model.heads import SUBSCORE_NAMES, pair_distances
from hybridplan.model.network import AnchDriveNet
from hybridplan.scene import Agents, Command, EgoState, Lane, MapData, Scene

TINY_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "model" / "tiny.yaml"


def _tiny(**over) -> ModelConfig:
    return load_config(ModelConfig, TINY_CONFIG, [f"{k}={v}" for k, v in over.items()])


def _batch(cfg, scenes, n):
    fx = FeatureExtractor(cfg.features)
    picked = [scenes[i % len(scenes)] for i in range(n)]
    return collate([fx(s.observation()) for s in picked], [fx.targets(s) for s in picked])


def _net(cfg, scenes):
    torch.manual_seed(0)
    return AnchDrivePolicy.from_config(cfg).net.train()


def test_proposal_shapes_and_sources(scenes):
    cfg = _tiny()
    policy = AnchDrivePolicy.from_config(cfg)
    props = policy.propose(scenes[0].observation())
    assert isinstance(props, Proposals)
    m = cfg.anchors.num_static + 4
    assert props.trajectories_xyh.shape == (m, 8, 3) and props.anchors_xyh.shape == (m, 8, 3)
    assert props.scores.shape == (m,) and np.all((props.scores >= 0) & (props.scores <= 1))
    assert props.anchor_source == ("static",) * cfg.anchors.num_static + ("bev", "objects", "map", "command")
    assert set(props.subscores) == set(SUBSCORE_NAMES) and all(v.shape == (m,) for v in props.subscores.values())
    assert props.best_index == int(np.argmax(props.selection))


def test_ablation_switches(scenes):
    static_only = AnchDrivePolicy.from_config(_tiny(**{"anchors.dynamic_heads": "[]"}))
    p = static_only.propose(scenes[0])
    assert p.anchor_source == ("static",) * 4 and static_only.net.dynamic is None
    two = AnchDrivePolicy.from_config(_tiny(**{"anchors.dynamic_heads": "[map, bev]", "anchors.num_static": 6}))
    assert two.propose(scenes[0]).anchor_source == ("static",) * 6 + ("bev", "map")
    bare = AnchDrivePolicy.from_config(_tiny(**{"forecast.enabled": "false", "subscores.enabled": "false",
                                                "loss.positive": "anchor"}))
    p = bare.propose(scenes[0])
    assert p.forecast is None and p.subscores is None and np.array_equal(p.selection, p.scores)


def test_run_without_forecasts_leaves_the_rest_unchanged(scenes):
    policy = AnchDrivePolicy.from_config(_tiny())
    with_fc, without = policy.run(scenes[:2]).proposals, policy.run(scenes[:2], forecasts=False).proposals
    for a, b in zip(with_fc, without):
        assert a.forecast is not None and b.forecast is None
        np.testing.assert_array_equal(a.trajectories_xyh, b.trajectories_xyh)
        np.testing.assert_array_equal(a.selection, b.selection)
        assert all(np.array_equal(a.subscores[k], b.subscores[k]) for k in a.subscores)


def test_dynamic_log_offset_shifts_only_dynamic_modes(scenes):
    k = _tiny().anchors.num_static
    for rule in ("learned", "imitation"):
        shifted = AnchDrivePolicy.from_config(_tiny(**{"selection.rule": rule, "selection.dynamic_log_offset": -2.0}))
        plain = AnchDrivePolicy.from_config(_tiny(**{"selection.rule": rule})).propose(scenes[0]).selection
        sel = shifted.propose(scenes[0]).selection
        np.testing.assert_allclose(sel[:k], plain[:k], rtol=1e-6)
        if rule == "learned":
            np.testing.assert_allclose(sel[k:], plain[k:] - 2.0, rtol=1e-6, atol=1e-6)
        else:
            np.testing.assert_allclose(sel[k:], plain[k:] * np.exp(-2.0), rtol=1e-6)
    never = AnchDrivePolicy.from_config(_tiny(**{"selection.dynamic_log_offset": -1e6})).propose(scenes[0])
    assert never.best_index < k
    with pytest.raises(Exception, match="dynamic_log_offset"):
        _tiny(**{"selection.dynamic_log_offset": 1.0})


def test_deterministic_per_scene_and_seed_fresh_across_scenes(scenes):
    policy = AnchDrivePolicy.from_config(_tiny(), seed=3)
    a = policy.propose(scenes[1])
    b = policy.propose(scenes[1])
    assert np.array_equal(a.trajectories_xyh, b.trajectories_xyh) and np.array_equal(a.scores, b.scores)
    batch = policy.propose_batch([scenes[0], scenes[1]])
    assert np.allclose(batch[1].trajectories_xyh, a.trajectories_xyh, atol=1e-5)
    other = AnchDrivePolicy.from_config(_tiny(), seed=4).propose(scenes[1])
    assert not np.allclose(other.trajectories_xyh, a.trajectories_xyh)
    n0, n1 = policy.noise([scenes[0], scenes[1]])
    assert not torch.allclose(n0, n1), "each scene gets its own noise draw"
    for steps in range(1, 6):
        p = AnchDrivePolicy.from_config(_tiny(), denoising_steps=steps).propose(scenes[1])
        assert np.all(np.isfinite(p.trajectories_xyh))


def test_untrained_refinement_is_the_identity(scenes):
    """Zero-initialised offsets: without noise the refined candidates are exactly the anchors."""
    policy = AnchDrivePolicy.from_config(_tiny(), inference_t=8)
    batch = policy._batch([scenes[0], scenes[2]])
    out = policy.net.sample(batch, 2, noise_n=None)
    assert torch.allclose(out.poses, out.anchors, atol=1e-4)
    ctx = policy.net.encode(batch)
    x = torch.randn(2, 8, 4, 2) * 0.3
    t = torch.tensor([0, 0])
    for layer_out in policy.net.decode(ctx, x, t):
        assert torch.allclose(layer_out.coeffs_n, x / policy.net.scheduler.alpha_bar(t, x).sqrt(), atol=1e-6)


def test_straight_anchor_stays_straight(scenes):
    """A straight residual anchor refined without noise by an untrained model keeps y = 0 and heading 0."""
    anchors = np.zeros((4, 4, 2), np.float32)
    anchors[:, 0, 0] = [-4.0, -1.0, 1.0, 4.0]
    policy = AnchDrivePolicy.from_config(_tiny(**{"anchors.dynamic_heads": "[]"}), static_anchors=anchors)
    out = policy.net.sample(policy._batch([scenes[0]]), 2, noise_n=None)
    assert torch.allclose(out.poses[..., 1:], torch.zeros_like(out.poses[..., 1:]), atol=1e-5)
    assert torch.all(torch.diff(out.poses[0, :, :, 0], dim=-1) >= -1e-5), "x never runs backwards"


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
    noise = torch.randn(2, 8, 4, 2, generator=torch.Generator().manual_seed(0))
    a, b = net.sample(batch, 2, noise), net.sample(garbage, 2, noise)
    assert torch.allclose(a.poses, b.poses, atol=1e-5) and torch.allclose(a.scores, b.scores, atol=1e-6)
    assert torch.allclose(a.subscores, b.subscores, atol=1e-5)


def test_forecast_shapes_and_masks(scenes):
    cfg = _tiny()
    policy = AnchDrivePolicy.from_config(cfg)
    scene = max(scenes, key=lambda s: len(s.agents))
    fc = policy.propose(scene).forecast
    n = min(len(scene.agents), cfg.features.tokens.max_objects)
    assert fc.xy_m.shape == (n, cfg.forecast.modes, 41, 2) and fc.probs.shape == (n, cfg.forecast.modes)
    assert np.allclose(fc.probs.sum(1), 1.0, atol=1e-5)
    rows = fc.agent_rows
    assert np.allclose(fc.xy_m[:, :, 0], scene.agents.xy_m[rows][:, None], atol=1e-3), "forecasts start at the box"
    assert np.allclose(fc.heading_rad[:, :, 0], scene.agents.heading_rad[rows][:, None], atol=1e-5)
    order = np.argsort(np.linalg.norm(scene.agents.xy_m, axis=1), kind="stable")[:n]
    assert np.array_equal(rows, order)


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
    cfg = _tiny(**{"diffusion.train_max_t": 1, "diffusion.inference_t": 2, "network.d_model": 32,
                   "network.dropout": 0.0, "selection.rule": "imitation"})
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
    out = net.sample(batch, 2)
    top = out.poses[torch.arange(32), out.selection.argmax(1)]
    gt = batch["future_xyh"][..., :2]
    ade = float((top[..., :2] - gt).norm(dim=-1).mean())
    t = torch.arange(1, 9) * 0.5
    cv = torch.stack([batch["ego"][:, 15, None] * 10.0 * t, torch.zeros(32, 8)], -1)
    cv_ade = float((cv - gt).norm(dim=-1).mean())
    assert ade < 1.2 and ade < 0.6 * cv_ade, f"top-mode ADE {ade:.2f} m (constant velocity {cv_ade:.2f} m)"
    assert float(parts["dyn_wta"]) < 0.25 * first["dyn_wta"]
    assert float(parts["traj"]) < 0.5 * first["traj"]
    assert float(parts["forecast"]) < first["forecast"]


def _mirror_scene(scene: Scene) -> Scene:
    """The scene reflected in the ego's x axis, built field by field (the reference for `mirror_batch`)."""
    def pts(xy):
        return np.asarray(xy) * [1.0, -1.0]

    e, a = scene.ego, scene.agents
    ego = EgoState(pts(e.history_xy_m), -e.history_heading_rad, e.history_speed_mps, e.history_accel_mps2,
                   e.length_m, e.width_m)
    agents = Agents(a.id, a.type, pts(a.xy_m), -a.heading_rad, a.length_m, a.width_m, pts(a.velocity_mps),
                    pts(a.history_xy_m), -a.history_heading_rad, a.history_valid)
    lanes = tuple(Lane(ln.id, pts(ln.right_xy_m), pts(ln.left_xy_m), pts(ln.center_xy_m), ln.successors,
                       ln.predecessors, ln.right_id, ln.right_same_direction, ln.left_id, ln.left_same_direction,
                       ln.speed_limit_mps) for ln in scene.map.lanes)
    swap = {Command.LEFT: Command.RIGHT, Command.RIGHT: Command.LEFT}
    return replace(scene, ego=ego, agents=agents, map=MapData(lanes), command=swap.get(scene.command, scene.command),
                   truth=None)


def test_mirroring_matches_a_mirrored_scene(scenes):
    cfg = _tiny(**{"features.raster.size_px": 64})
    fx = FeatureExtractor(cfg.features)
    scene = max(scenes, key=lambda s: len(s.agents)).observation()
    scene = replace(scene, command=Command.LEFT)
    flipped = mirror_batch(collate([fx(scene)]), torch.tensor([True]))
    ref = collate([fx(_mirror_scene(scene))])
    assert int(flipped["command"]) == int(Command.RIGHT) == int(ref["command"])
    assert torch.allclose(flipped["ego"], ref["ego"], atol=1e-6)
    assert torch.allclose(flipped["objects"], ref["objects"], atol=1e-5)
    def tokens(batch):  # polyline tokens as rows (type, points), sorted: equal distances may tie in order
        rows = torch.cat([batch["map_type"][0, :, None].float(), batch["map_points"][0].flatten(1)], dim=1)
        rows = rows[batch["map_mask"][0]].numpy()
        return rows[np.lexsort(np.round(rows, 4).T[::-1])]
    assert np.allclose(tokens(flipped), tokens(ref), atol=1e-5)
    a, b = flipped["raster"].float(), ref["raster"].float()
    near = torch.nn.functional.max_pool2d
    assert not ((a > 0) & (near(b, 3, 1, 1) == 0)).any() and not ((b > 0) & (near(a, 3, 1, 1) == 0)).any(), \
        "the flipped raster is the mirrored scene's raster up to one pixel of rasterisation"
    same = mirror_batch(collate([fx(scene)]), torch.tensor([False]))
    assert torch.equal(same["raster"], collate([fx(scene)])["raster"])


def test_shipped_configs_validate():
    root = TINY_CONFIG.parent
    for name in ("anchdrive", "static_anchors", "tiny"):
        cfg = load_config(ModelConfig, root / f"{name}.yaml")
        assert cfg.anchors.num_static + len(cfg.anchors.dynamic_heads) == {"anchdrive": 20, "static_anchors": 16,
                                                                           "tiny": 8}[name]
    assert read_yaml(root / "static_anchors.yaml")["anchors"]["dynamic_heads"] == []


def test_rejects_bad_anchor_shape():
    with pytest.raises(ValueError, match="static anchors"):
        AnchDriveNet(_tiny(), torch.zeros(3, 8, 3), torch.ones(4, 2))
    with pytest.raises(ValueError, match="coefficient scale"):
        AnchDriveNet(_tiny(), torch.zeros(4, 4, 2), torch.ones(8, 2))


def test_model_pass_scores_extra_candidates_like_its_own(scenes):
    policy = AnchDrivePolicy.from_config(_tiny())
    mp = policy.run([scenes[0], scenes[1]])
    own = mp.proposals[1]
    again = mp.subscores(1, own.trajectories_xyh)
    assert all(np.allclose(again[k], own.subscores[k], atol=1e-5) for k in own.subscores)
    extra = mp.subscores(0, np.zeros((3, 8, 3)))
    assert set(extra) == set(SUBSCORE_NAMES) and extra["NC"].shape == (3,)


def test_extra_candidates_scored_in_the_pass_match_a_separate_call(scenes):
    policy = AnchDrivePolicy.from_config(_tiny())
    rng = np.random.default_rng(0)
    extra = [rng.normal(0, 5, (3, 8, 3)), rng.normal(0, 5, (1, 8, 3))]     # padded to 3 for the second scene
    plain, joint = policy.run(scenes[:2]), policy.run(scenes[:2], extra_xyh=extra)
    for i in range(2):
        a, b = plain.proposals[i], joint.proposals[i]
        assert a.extra_subscores is None and np.array_equal(a.trajectories_xyh, b.trajectories_xyh)
        assert all(np.allclose(a.subscores[k], b.subscores[k], atol=1e-6) for k in SUBSCORE_NAMES)
        alone = plain.subscores(i, extra[i])
        assert all(b.extra_subscores[k].shape == (len(extra[i]),) for k in SUBSCORE_NAMES)
        assert all(np.allclose(b.extra_subscores[k], alone[k], atol=1e-6) for k in SUBSCORE_NAMES)
    with pytest.raises(ValueError, match="extra_xyh: 1 candidate sets for 2 scenes"):
        policy.run(scenes[:2], extra_xyh=extra[:1])


def test_map_probes_read_the_drivable_area_under_the_box():
    from hybridplan.data.synthetic import straight_road
    from hybridplan.model.network import box_probe_points

    policy = AnchDrivePolicy.from_config(load_config(ModelConfig, TINY_CONFIG.parent / "anchdrive.yaml"))
    scene = straight_road(n_lanes=3).observation()
    ctx = policy.net.encode(policy._batch([scene]))
    t = torch.arange(1, 9) * 0.5
    on_road = torch.stack([4.0 * t, torch.zeros(8)], -1)
    off_road = torch.stack([4.0 * t, torch.full((8,), 25.0)], -1)
    corners = box_probe_points(torch.stack([on_road, off_road])[None], ctx.ego_size_m)
    assert corners.shape == (1, 2, 8, 5, 2)
    assert torch.allclose(corners[0, 0, :, 4], on_road) and torch.allclose(corners[0, 0, 0, 0],
                                                                        torch.tensor([2.0 + 2.4, 0.95]), atol=1e-5)
    probes = policy.net.probe(ctx, corners.flatten(2, 3))
    drivable, inside = probes[..., 0], probes[..., -1]
    assert torch.all(inside == 1)
    assert torch.all(drivable[0, 0] > 0.99) and torch.all(drivable[0, 1] < 0.01)


def test_dynamic_modes_inherit_the_prior_of_their_nearest_static_anchor():
    net = AnchDrivePolicy.from_config(_tiny(**{"loss.positive": "static"})).net
    k = net.config.anchors.num_static
    scores = torch.tensor([[0.4, 0.2, 0.1, 0.1, 0.05, 0.05, 0.05, 0.05]])
    xy = torch.zeros(1, 8, 8, 2)
    xy[0, :k, :, 0] = torch.arange(k, dtype=torch.float32)[:, None] * 10.0        # static anchors at x = 0, 10, 20, 30
    xy[0, k:, :, 0] = torch.tensor([29.0, 1.0, 12.0, 18.0])[:, None]
    prior = net.imitation_prior(scores, xy)
    static = scores[0, :k] / scores[0, :k].sum()
    assert torch.allclose(prior[0, :k], static)
    assert torch.allclose(prior[0, k:], static[[3, 0, 1, 2]])
    other = AnchDrivePolicy.from_config(_tiny(**{"loss.positive": "anchor"})).net
    assert torch.equal(other.imitation_prior(scores, xy), scores)


def test_inference_noise_in_metres_matches_sampled_noise(scenes):
    net = _net(_tiny(), scenes)
    torch.manual_seed(1)
    anchor = torch.zeros(20000, 4, 2)
    speed = torch.full((20000,), 8.0)
    for t in (0, 8, 50):
        x_t = net.scheduler.add_noise(anchor, torch.randn_like(anchor), t)
        start = x_t / net.scheduler.alpha_bar(t, x_t).sqrt()
        moved = net.basis.points(net.norm.denormalise(start), speed) - net.basis.points(anchor, speed)
        rms = moved.square().sum(-1).mean().sqrt().item()
        assert rms == pytest.approx(net.inference_noise_m(t), rel=0.02, abs=1e-9)
    assert net.inference_noise_m(0) < net.inference_noise_m(8) < net.inference_noise_m(50)



def test_mirroring_flips_scored_candidates_of_flipped_rows_only(scenes):
    batch = _batch(_tiny(), scenes, 2)
    xy = torch.arange(2 * 3 * 8 * 2, dtype=torch.float32).view(2, 3, 8, 2)
    batch.update(cand_xy=xy, own_xy=xy + 1.0)
    out = mirror_batch(batch, torch.tensor([True, False]))
    for key in ("cand_xy", "own_xy"):
        assert torch.equal(out[key][0], batch[key][0] * torch.tensor([1.0, -1.0]))
        assert torch.equal(out[key][1], batch[key][1])


def _lane_policy(cfg):
    policy = AnchDrivePolicy.from_config(cfg)
    last = policy.net.forecaster.coeffs[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)
    return policy


def test_lane_following_base_with_zero_residual_is_the_rule_forecast(scenes):
    """A forecast head whose residual is zero returns the scorer's lane-following forecast of each slot,
    at the pose times and at every 0.1 s step, with headings along the motion."""
    from hybridplan.scoring.forecast import LaneFollowingForecaster

    cfg = _tiny(**{"forecast.base": "lane_following"})
    policy = _lane_policy(cfg)
    scene = max(scenes, key=lambda s: len(s.agents)).observation()
    fc = policy.propose(scene).forecast
    rule = LaneFollowingForecaster().forecast(scene.agents, 41, 0.1, map_data=scene.map)
    rows = fc.agent_rows
    for k in range(cfg.forecast.modes):
        np.testing.assert_allclose(fc.xy_m[:, k], rule.xy_m[rows], atol=1e-3)
    moving = np.linalg.norm(scene.agents.velocity_mps[rows], axis=1) > 2.0
    assert moving.any()
    step = rule.xy_m[rows][moving][:, 5] - rule.xy_m[rows][moving][:, 0]
    turn = fc.heading_rad[moving, 0, 5] - np.arctan2(step[:, 1], step[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * turn)), 0.0, atol=1e-4), "heading along the first 0.5 s"
    np.testing.assert_allclose(fc.heading_rad[:, :, 0] - scene.agents.heading_rad[rows][:, None], 0.0, atol=1e-5)


def test_lane_following_base_needs_the_rule_forecasts(scenes):
    cfg = _tiny(**{"forecast.base": "lane_following"})
    net = _net(cfg, scenes).eval()
    with pytest.raises(ValueError, match="objects_rule_xy"):
        net.encode(_batch(cfg, scenes, 1))


def test_mirroring_flips_the_rule_forecasts():
    from hybridplan.model.features import OBJECT_DIM, RULE_KEY

    xy = torch.tensor([[[[1.0, 2.0]] * 8], [[[3.0, -4.0]] * 8]])                    # (2, 1, 8, 2)
    batch = {RULE_KEY: xy, "raster": torch.zeros(2, 1, 4, 4, dtype=torch.uint8), "ego": torch.zeros(2, 22),
             "command": torch.zeros(2, dtype=torch.long), "objects": torch.zeros(2, 1, OBJECT_DIM),
             "map_points": torch.zeros(2, 1, 2, 2), "map_type": torch.zeros(2, 1, dtype=torch.long)}
    out = mirror_batch(batch, torch.tensor([True, False]))
    assert torch.equal(out[RULE_KEY][0], xy[0] * torch.tensor([1.0, -1.0])) and torch.equal(out[RULE_KEY][1], xy[1])


def test_rule_forecasts_from_the_rank_scorers_forecasts_are_the_same(scenes):
    """The planner hands the model the rank scorer's forecasts where it forecasts with the model's rule
    (the shipped configs), else the rule run on the scorer's lane index; the model's input is the same."""
    from hybridplan.planner import HybridPlanner
    from hybridplan.scoring import EPDMScorer, load_scoring_config

    planner = HybridPlanner.from_config(overrides=["smoother.enabled=false"])
    assert planner.scorer.forecaster == planner.policy.features.rule
    other = EPDMScorer(load_scoring_config(overrides=["forecast.accel_gain=0.5"]), mode="rank")
    assert other.forecaster != planner.policy.features.rule
    fx = FeatureExtractor(_tiny().features)
    for scene in scenes:
        obs = scene.observation()
        own = FeatureExtractor(_tiny().features).rule_forecasts(obs)
        shared = planner._model_rule_tracks(obs)
        assert shared is planner.scorer.context(obs).likely_tracks
        np.testing.assert_array_equal(fx.rule_forecasts(obs, shared), own)
        planner.scorer = other
        np.testing.assert_array_equal(fx.rule_forecasts(obs, planner._model_rule_tracks(obs)), own)
        planner.scorer = EPDMScorer(load_scoring_config(), mode="rank")
    obs = next(s.observation() for s in scenes if len(s.agents) > 1)
    shared = planner._model_rule_tracks(obs)
    with pytest.raises(ValueError, match="rule tracks"):
        fx.rule_forecasts(obs, shared.subset(np.arange(len(shared)) > 0))


def test_pair_distances_are_the_euclidean_distances_to_the_likely_and_the_nearest_mode():
    """Against a brute-force loop: the distance to the agent's likely mode and to its nearest mode at
    each step; a path point on an agent's point gives 0 (to 1e-6 m) and a finite gradient."""
    g = torch.Generator().manual_seed(4)
    ego = torch.randn(2, 3, 5, 2, generator=g) * 10
    agents = torch.randn(2, 4, 6, 5, 2, generator=g) * 10
    agents[1, 2, 3, 4] = ego[1, 0, 4]                      # one mode passes through a path point
    likely = torch.randint(0, 6, (2, 4), generator=g)
    d_likely, d_near = pair_distances(ego, agents, likely)
    e, a, lk = ego.numpy().astype(np.float64), agents.numpy().astype(np.float64), likely.numpy()
    for b in range(2):
        for c in range(3):
            for n in range(4):
                dist = np.linalg.norm(e[b, c][None] - a[b, n], axis=-1)     # (K, S)
                np.testing.assert_allclose(d_likely[b, c, n].numpy(), dist[lk[b, n]], rtol=1e-5, atol=1e-5)
                np.testing.assert_allclose(d_near[b, c, n].numpy(), dist.min(axis=0), rtol=1e-5, atol=1e-5)
    assert d_near[1, 0, 2, 4] <= 1e-6
    ego.requires_grad_(True)
    pair_distances(ego, agents, likely)[1].sum().backward()
    assert torch.isfinite(ego.grad).all()
