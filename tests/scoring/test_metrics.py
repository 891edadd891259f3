"""Known-answer tests of every EPDMS metric on synthetic scenes."""

import numpy as np
import pytest

from hybridplan.data.synthetic import (LANE_WIDTH_M, AgentSpec, junction_crossing, oncoming_lane, red_light,
                                       stopped_car, straight_road)
from hybridplan.scene import LightState
from hybridplan.scoring import apply_human_filter
from hybridplan.scoring.collision import CollisionType

from scoring_helpers import braking_plan, constant_speed_plan


def test_rear_ended_by_faster_car_is_not_at_fault(scorer):
    scene = straight_road(n_lanes=1, agents=[AgentSpec((-12.0, 0.0), speed_mps=20.0)])
    table = scorer.score(scene, constant_speed_plan(10.0)[None])
    col = table.collisions
    assert col.first_step[0, 0] > 0, "the test needs an actual collision"
    assert col.kind[0, 0] == CollisionType.REAR
    assert table.nc[0] == 1.0


def test_driving_into_stopped_car_is_at_fault(scorer):
    scene = stopped_car(distance_m=30.0, speed_mps=10.0)
    table = scorer.score(scene, constant_speed_plan(10.0)[None])
    assert table.collisions.kind[0, 0] == CollisionType.STOPPED_TRACK
    assert table.nc[0] == 0.0 and table.epdms[0] == 0.0
    stop = scorer.score(scene, braking_plan(10.0, 3.0)[None])
    assert stop.nc[0] == 1.0


def test_static_object_collision_scores_half(scorer):
    from hybridplan.scene import AgentType
    scene = straight_road(n_lanes=1, agents=[AgentSpec((25.0, 0.0), type=AgentType.STATIC_OBJECT,
                                                       length_m=1.0, width_m=1.0)])
    assert scorer.score(scene, constant_speed_plan(10.0)[None]).nc[0] == 0.5


def test_one_corner_off_the_road_fails_dac(scorer):
    from hybridplan.geometry import box_corners
    from hybridplan.scoring.geometry import area_flags
    scene = straight_road(n_lanes=1)
    ctx = scorer.context(scene)
    # a box yawed so that only its front-right corner crosses the right road edge (y = -1.75)
    xy = np.array([[[10.0, -0.85]]])
    heading = np.array([[-0.03]])
    corners = box_corners(xy, heading, 4.8, 1.9)
    assert (corners[0, 0, :, 1] < -LANE_WIDTH_M / 2).sum() == 1
    assert area_flags(ctx.geom, ctx.route, corners, xy).non_drivable[0, 0]
    # through the scorer: 0.6 m right of the centre keeps the box inside, 1.0 m puts its right side out
    assert scorer.score(scene, constant_speed_plan(10.0, -0.6)[None]).dac[0] == 1.0
    assert scorer.score(scene, constant_speed_plan(10.0, -1.0)[None]).dac[0] == 0.0


def _lateral_move_plan(speed, y_target, t_move):
    t = np.arange(1, 9) * 0.5
    y = y_target * np.clip(t / t_move, 0, 1)
    return np.column_stack([speed * t, y, np.zeros(8)])


def test_seven_metres_in_oncoming_lane_fails_ddc(scorer):
    scene = oncoming_lane(speed_mps=10.0)
    table = scorer.score(scene, _lateral_move_plan(10.0, LANE_WIDTH_M, 1.0)[None])
    assert table.oncoming[0].sum() >= 10
    assert table.ddc[0] == 0.0
    assert scorer.score(scene, constant_speed_plan(10.0)[None]).ddc[0] == 1.0


def test_ddc_thresholds_on_distance_per_second_in_oncoming_lane(scorer):
    from hybridplan.data.synthetic import lane_from_center, make_scene, straight
    # the route lane (+x) lies at y = -3.5; the ego drives +x in lane 2 at y = 0, which runs -x
    route_lane = lane_from_center(1, straight(-50.0, 150.0, -LANE_WIDTH_M), left_id=2, left_same_direction=False)
    wrong = lane_from_center(2, straight(150.0, -50.0, 0.0), left_id=1, left_same_direction=False)
    path = straight(-50.0, 150.0, 0.0)
    for speed, expect in ((1.5, 1.0), (3.0, 0.5), (7.0, 0.0)):
        scene = make_scene("wrong_way", [route_lane, wrong], (1,), path, speed_mps=speed)
        table = scorer.score(scene, constant_speed_plan(speed)[None])
        assert table.oncoming[0].all()
        assert table.ddc[0] == expect, speed


def test_crossing_a_red_light_fails_tlc(scorer):
    scene = red_light(speed_mps=8.0)
    assert scorer.score(scene, constant_speed_plan(8.0)[None]).tlc[0] == 0.0
    assert scorer.score(scene, braking_plan(8.0, 2.0)[None]).tlc[0] == 1.0
    green = red_light(speed_mps=8.0, state=LightState.GREEN)
    assert scorer.score(green, constant_speed_plan(8.0)[None]).tlc[0] == 1.0


def test_offset_held_for_two_and_a_half_seconds_fails_lk(scorer):
    scene = straight_road(n_lanes=3)
    t = np.arange(1, 9) * 0.5
    plan = np.column_stack([10.0 * t, np.where(t >= 1.0, 0.8, 0.4), np.zeros(8)])
    table = scorer.score(scene, plan[None])
    assert table.lk[0] == 0.0
    small = np.column_stack([10.0 * t, np.full(8, 0.3), np.zeros(8)])
    assert scorer.score(scene, small[None]).lk[0] == 1.0


def test_lk_counter_pauses_in_intersections(scorer):
    scene = junction_crossing(speed_mps=8.0)
    ctx = scorer.context(scene)
    d = np.full((1, 41), 1.0)
    inter = np.zeros((1, 41), dtype=bool)
    inter[:, 5:35] = True  # 5 counted steps before, 6 after: 11 < 20
    assert scorer._lane_keeping(d, inter)[0] == 1.0
    assert scorer._lane_keeping(d, np.zeros_like(inter))[0] == 0.0
    assert ctx.geom.intersection_mask.any()


def test_hard_braking_fails_hc(scorer):
    scene = straight_road(speed_mps=12.0)
    assert scorer.score(scene, braking_plan(12.0, 6.0)[None]).hc[0] == 0.0
    assert scorer.score(scene, braking_plan(12.0, 1.0)[None]).hc[0] == 1.0


def test_ec_zero_for_sharply_disagreeing_consecutive_plans(scorer):
    scene = straight_road(speed_mps=10.0)
    # the previous plan (made at -0.5 s, here in the current frame) drives on at 10 m/s
    t_prev = np.arange(1, 9) * 0.5 - 0.5
    previous = np.column_stack([-5.0 + 10.0 * (t_prev + 0.5), np.zeros(8), np.zeros(8)])
    steady = scorer.score(scene, constant_speed_plan(10.0)[None], previous=previous)
    assert steady.ec[0] == 1.0
    swerve = np.column_stack([10.0 * np.arange(1, 9) * 0.5, 2.0 * np.sin(np.arange(1, 9) * 1.5), np.zeros(8)])
    sharp = scorer.score(scene, np.stack([braking_plan(10.0, 4.0), swerve]), previous=previous)
    assert np.all(sharp.ec == 0.0)
    assert np.all(scorer.score(scene, braking_plan(10.0, 4.0)[None]).ec == 1.0), "no previous plan: EC = 1"


def test_ec_follows_the_previous_plan_given_on_each_call(scorer):
    """The previous plan's simulation is kept with the scene's context between calls (the planner's
    ranking and its re-check pass the same plan); another plan, or the same array changed, is simulated anew."""
    scene = straight_road(speed_mps=10.0)
    t_prev = np.arange(1, 9) * 0.5 - 0.5
    steady = np.column_stack([-5.0 + 10.0 * (t_prev + 0.5), np.zeros(8), np.zeros(8)])
    swerve = np.column_stack([10.0 * np.arange(1, 9) * 0.5, 2.0 * np.sin(np.arange(1, 9) * 1.5), np.zeros(8)])
    plan = constant_speed_plan(10.0)[None]
    assert scorer.score(scene, plan, previous=steady).ec[0] == 1.0
    assert scorer.score(scene, plan, previous=swerve).ec[0] == 0.0
    assert scorer.score(scene, plan, previous=steady).ec[0] == 1.0
    changed = steady.copy()
    assert scorer.score(scene, plan, previous=changed).ec[0] == 1.0
    changed[:] = swerve
    assert scorer.score(scene, plan, previous=changed).ec[0] == 0.0


def test_ep_is_progress_over_the_best_reference(scorer):
    scene = straight_road(speed_mps=10.0)
    table = scorer.score(scene, np.stack([constant_speed_plan(10.0), constant_speed_plan(5.0)]))
    assert table.ep[0] > 0.8 and table.ep[1] == pytest.approx(table.ep[0] * table.progress_m[1] / table.progress_m[0])
    np.testing.assert_allclose(table.progress_m[0], 40.0, atol=1e-6)
    stopped = straight_road(speed_mps=0.0)
    assert scorer.score(stopped, np.zeros((1, 8, 3))).ep[0] in (0.0, 1.0)


def test_aggregate_matches_formula(scorer):
    """With a previous plan EC is weighted in (/16); without one NAVSIM's final score leaves EC's weight
    out (/14; the known answer changed from EC = 1 over /16 when that rule was adopted)."""
    scene = straight_road()
    plans = np.stack([constant_speed_plan(10.0), braking_plan(10.0, 6.0)])
    t_prev = np.arange(1, 9) * 0.5
    previous = np.column_stack([-5.0 + 10.0 * t_prev, np.zeros(8), np.zeros(8)])
    for prev, with_ec in ((None, False), (previous, True)):
        table = scorer.score(scene, plans, previous=prev)
        assert table.ec_available == with_ec
        for k in range(2):
            r = table.row(k)
            weighted = 5 * r["ep"] + 5 * r["ttc"] + 2 * r["lk"] + 2 * r["hc"]
            weighted = (weighted + 2 * r["ec"]) / 16 if with_ec else weighted / 14
            assert r["epdms"] == pytest.approx(r["nc"] * r["dac"] * r["ddc"] * r["tlc"] * weighted)


def test_ttc_counts_agents_ahead_only(scorer):
    ahead = straight_road(n_lanes=1, agents=[AgentSpec((20.0, 0.0), speed_mps=2.0)])
    assert scorer.score(ahead, braking_plan(10.0, 1.0)[None]).ttc[0] == 0.0
    beside = straight_road(n_lanes=2, agents=[AgentSpec((3.0, LANE_WIDTH_M), speed_mps=10.0)])
    assert scorer.score(beside, constant_speed_plan(10.0)[None]).ttc[0] == 1.0


def test_human_filter_sets_metric_to_one_where_human_fails(scorer):
    scene = stopped_car(distance_m=30.0, speed_mps=10.0)   # the recorded human drives into the car
    human = scorer.score_human(scene)
    assert human.nc[0] == 0.0
    table = scorer.score(scene, constant_speed_plan(10.0)[None])
    filtered = apply_human_filter(table, human, scorer.config.weights)
    assert table.nc[0] == 0.0 and filtered.nc[0] == 1.0 and filtered.epdms[0] > 0
    again, human2 = scorer.score_filtered(scene, constant_speed_plan(10.0)[None])
    assert again.nc[0] == 1.0 and human2.nc[0] == 0.0
