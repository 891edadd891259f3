"""Scorer plumbing: modes, bad input, config, caching, PDM planner, comfort reuse."""

from dataclasses import replace

import numpy as np
import pytest

from hybridplan.config import ConfigError
from hybridplan.data.synthetic import AgentSpec, all_scenes, make_scene, lane_from_center, straight, straight_road
from hybridplan.scene import Command
from hybridplan.scoring import EPDMScorer, load_scoring_config
from hybridplan.scoring.pdm import PDMClosedPlanner

from scoring_helpers import constant_speed_plan


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="weights.epp"):
        load_scoring_config({"weights": {"epp": 1}})
    with pytest.raises(ConfigError, match="lk.max_offset_m"):
        load_scoring_config({"lk": {"max_offset_m": -1}})
    cfg = load_scoring_config(None, overrides=["weights.ep=4"])
    assert cfg.weights.ep == 4


def test_rank_mode_never_reads_truth(rank_scorer):
    for scene in all_scenes():
        obs = scene.observation()
        table = rank_scorer.score(obs, np.stack([scene.truth.ego_future_xyh, constant_speed_plan(5.0)]))
        assert table.mode == "rank" and np.all(np.isfinite(table.epdms))


def test_eval_mode_needs_truth(scorer):
    with pytest.raises(ValueError, match="ground truth"):
        scorer.score(straight_road().observation(), constant_speed_plan(10.0)[None])


def test_rank_mode_uses_forecasts_not_recorded_futures(scorer):
    from hybridplan.data.synthetic import lead_vehicle_braking
    scene = lead_vehicle_braking(gap_m=15.0, speed_mps=12.0, brake_mps2=-6.0)
    plan = constant_speed_plan(12.0)[None]
    assert scorer.score(scene, plan).nc[0] == 0.0          # the recorded lead brakes into the plan
    forecast_only = EPDMScorer(load_scoring_config(overrides=["robust.brake_lead.enabled=false"]), mode="rank")
    assert forecast_only.score(scene.observation(), plan).nc[0] == 1.0  # the lead keeps its speed: no collision


def test_nan_and_inf_candidates_score_zero_and_are_invalid(scorer, rank_scorer):
    scene = straight_road()
    plans = np.stack([constant_speed_plan(10.0)] * 4)
    plans[1, 3, 0] = np.nan
    plans[2, 5, 2] = np.inf
    plans[3, 0, 1] = 1e9
    for s, sc in ((scene, scorer), (scene.observation(), rank_scorer)):
        table = sc.score(s, plans)
        assert table.valid.tolist() == [True, False, False, False]
        assert table.epdms[0] > 0.5 and np.all(table.epdms[1:] == 0) and np.all(table.nc[1:] == 0)


def test_bad_shape_is_rejected_before_scoring(scorer):
    with pytest.raises(ValueError, match=r"\(K, 8, 3\)"):
        scorer.score(straight_road(), np.zeros((2, 7, 3)))


def test_no_agents(scorer):
    table = scorer.score(straight_road(agents=[]), constant_speed_plan(10.0)[None])
    assert table.nc[0] == 1.0 and table.ttc[0] == 1.0


def test_agent_overlapping_ego_at_t0_is_ignored(scorer, rank_scorer):
    scene = straight_road(agents=[AgentSpec((1.0, 0.3), speed_mps=10.0)])
    for s, sc in ((scene, scorer), (scene.observation(), rank_scorer)):
        table = sc.score(s, constant_speed_plan(10.0)[None])
        assert table.collisions.ignored_agents.all()      # every row of the agent (rank: its braking lead too)
        assert table.nc[0] == 1.0


def test_degenerate_polylines_do_not_raise(scorer, rank_scorer):
    good = lane_from_center(1, straight(-50.0, 150.0, 0.0))
    from hybridplan.scene import Lane
    point_lane = Lane(2, np.array([[5.0, 5.0], [5.0, 5.0]]), np.array([[5.0, 5.0], [5.0, 5.0]]),
                      np.array([[5.0, 5.0], [5.0, 5.0]]))
    bowtie = Lane(3, np.array([[0.0, 10.0], [10.0, 14.0]]), np.array([[10.0, 10.0], [0.0, 14.0]]),
                  np.array([[5.0, 10.0], [5.0, 14.0]]))
    scene = make_scene("degenerate", [good, point_lane, bowtie], (1,), good.center_xy_m)
    from hybridplan.scene import Route
    scene = replace(scene, truth=replace(scene.truth, route=Route((1,), np.array([[0.0, 0.0], [0.0, 0.0]]))))
    for s, sc in ((scene, scorer), (scene.observation(), rank_scorer)):
        table = sc.score(s, constant_speed_plan(10.0)[None])
        assert np.all(np.isfinite(table.epdms))


def test_ego_off_every_lane_uses_straight_fallback_route(rank_scorer):
    lane = lane_from_center(1, straight(-50.0, 150.0, 20.0))
    scene = make_scene("offroad", [lane], (1,), straight(-50.0, 150.0, 0.0))
    table = rank_scorer.score(scene.observation(), constant_speed_plan(10.0)[None])
    assert table.dac[0] == 0.0 and np.isfinite(table.ep[0])


def test_context_is_built_once_per_scene(scorer):
    scene = straight_road()
    a = scorer.context(scene)
    scorer.score(scene, constant_speed_plan(10.0)[None])
    assert scorer.context(scene) is a
    assert scorer.context(straight_road()) is not a


def _fork_scene():
    ang = np.linspace(0.0, np.pi / 2, 40)
    lanes = [lane_from_center(1, straight(-40.0, 5.0, 0.0), successors=(3, 2)),
             lane_from_center(2, straight(5.0, 150.0, 0.0), predecessors=(1,)),
             lane_from_center(3, np.column_stack([5.0 + 30 * np.sin(ang), 30 * (1 - np.cos(ang))]), predecessors=(1,))]
    return make_scene("fork", lanes, (1, 2), straight(-40.0, 150.0, 0.0), speed_mps=10.0)


def test_context_is_rebuilt_for_a_copy_with_another_speed_limit_or_command():
    """Issue #15: a scene copied with `dataclasses.replace` reused its original's context."""
    scene = _fork_scene()
    for scorer, view in ((EPDMScorer(mode="eval"), scene), (EPDMScorer(mode="rank"), scene.observation())):
        fractions = np.asarray(scorer.config.reference.speed_fractions)
        np.testing.assert_allclose(np.unique(scorer.context(view).proposals.target_speed_mps), 15.0 * fractions)
        slow = replace(view, speed_limit_mps=5.0)
        np.testing.assert_allclose(np.unique(scorer.context(slow).proposals.target_speed_mps), 5.0 * fractions)
        assert scorer.context(view) is scorer.context(view)
    rank = EPDMScorer(mode="rank")
    obs = scene.observation()
    assert rank.context(obs).route.route.lane_ids[:2] == (1, 2)
    assert rank.context(replace(obs, command=Command.LEFT)).route.route.lane_ids[:2] == (1, 3)


def test_pdm_planner_reads_only_observation_and_avoids_stopped_car():
    from hybridplan.data.synthetic import stopped_car
    planner = PDMClosedPlanner()
    scene = stopped_car(distance_m=30.0, speed_mps=10.0)
    details = planner.plan_with_details(scene)
    assert details.poses_xyh.shape == (8, 3) and np.all(np.isfinite(details.poses_xyh))
    assert details.proposals.poses_xyh.shape == (15, 8, 3)
    judged = EPDMScorer(mode="eval").score(scene, details.poses_xyh[None])
    assert judged.nc[0] == 1.0 and judged.ttc[0] == 1.0
    free = planner.plan(straight_road(speed_mps=10.0))
    assert free[-1, 0] > 40.0


def test_batched_comfort_equals_solvers_comfort():
    from solvers.comfort import comfort_series
    from hybridplan.scoring.comfort import comfort_series_batch
    rng = np.random.default_rng(0)
    t = np.arange(56) * 0.1
    xy = np.stack([np.column_stack([10 * t + rng.normal(0, 0.05, 56), np.sin(t) + rng.normal(0, 0.05, 56)])
                   for _ in range(3)])
    h = np.stack([0.1 * np.cos(t) + rng.normal(0, 0.01, 56) for _ in range(3)])
    batch = comfort_series_batch(xy, h, 0.1)
    for k in range(3):
        single = comfort_series(xy[k], h[k], 0.1)
        for name, values in single.items():
            np.testing.assert_allclose(batch[name][k], values, atol=1e-9)


def test_idm_proposals_follow_the_idm_law():
    """On an empty road the only leader is the route's end: the fastest centred proposal equals a plain
    scalar IDM toward it; behind a stopped car every centred proposal stops short of it by the
    minimum gap, and no proposal accelerates beyond a_max."""
    from hybridplan.data.synthetic import stopped_car
    rank = EPDMScorer(mode="rank")
    idm = rank.config.reference.idm
    free = straight_road(speed_mps=12.0).observation()
    ctx = rank.context(free)
    props = ctx.proposals
    k = int(np.argmax(np.where(props.lateral_offset_m == 0.0, props.target_speed_mps, -1.0)))
    s, v, target = float(ctx.route.project(np.zeros((1, 2)))[0]), 12.0, float(props.target_speed_mps[k])
    stop = ctx.route.length_m - free.ego.length_m / 2
    expected = [s]
    for _ in range(40):
        s_star = idm.min_gap_m + max(0.0, v * idm.headway_s + v * v / (2 * np.sqrt(idm.accel_max_mps2 * idm.decel_mps2)))
        accel = idm.accel_max_mps2 * (1 - (v / target) ** idm.exponent - (s_star / (stop - s)) ** 2)
        v = max(0.0, v + min(max(accel, -idm.decel_mps2), idm.accel_max_mps2) * 0.1)
        s += v * 0.1
        expected.append(s)
    np.testing.assert_allclose(ctx.route.project(props.dense_xyh[k, :, :2]), expected, atol=1e-9)
    scene = stopped_car(distance_m=30.0, speed_mps=10.0)
    props = rank.context(scene.observation()).proposals
    car_rear_x = 30.0 - 4.5 / 2                           # AgentSpec's default length is 4.5 m
    front = props.dense_xyh[props.lateral_offset_m == 0.0, :, 0] + scene.ego.length_m / 2
    assert np.all(front <= car_rear_x - idm.min_gap_m + 1e-6)
    speed = np.diff(props.dense_xyh[..., 0], axis=1) / 0.1
    assert np.all(np.diff(speed, axis=1) / 0.1 <= idm.accel_max_mps2 + 1e-6)
