"""Traffic lights: TLC on recorded states (eval) and on the t0 state (rank), and PDM-Closed's red-light stops.

`light_turning_red`: the light governs the junction lane past the stop line at x = 30 m (as the loader
writes SinD's lights; a light on the approach lane whose end is the line is scored the same way); the
ego (box 4.8 m, centre at x = 0) drives at the scene speed, so a constant-speed plan's front reaches the
line when 2.4 + v t = 30.
"""

import numpy as np
import pytest

from hybridplan.data.synthetic import LANE_WIDTH_M, AgentSpec, lane_from_center, light_turning_red, make_scene, straight
from hybridplan.scene import LightState, TrafficLight
from hybridplan.scoring import EPDMScorer
from hybridplan.scoring.pdm import PDMClosedPlanner

from scoring_helpers import braking_plan, constant_speed_plan

LINE_X_M = 30.0
FRONT_M = 2.4


def test_entering_after_the_light_turned_red_fails_tlc_in_eval(scorer):
    # front at the line at t = 27.6 / 12 = 2.3 s: red from 2.0 s, still yellow until 3.0 s
    late = light_turning_red(speed_mps=12.0, yellow_at_s=1.0, red_at_s=2.0)
    plans = np.stack([constant_speed_plan(12.0), braking_plan(12.0, 3.0)])  # the second stops 26.4 m out
    table = scorer.score(late, plans)
    assert table.tlc.tolist() == [0.0, 1.0]
    assert table.states.xy_m[1, -1, 0] + FRONT_M < LINE_X_M
    on_yellow = light_turning_red(speed_mps=12.0, yellow_at_s=1.0, red_at_s=3.0)
    assert scorer.score(on_yellow, plans).tlc.tolist() == [1.0, 1.0], "entering on yellow is no violation (NAVSIM)"


def test_rank_mode_holds_the_t0_state(rank_scorer):
    plans = np.stack([constant_speed_plan(12.0), braking_plan(12.0, 3.0)])
    # green at t0: the planner cannot know it turns red, so entering at 2.3 s passes
    green = light_turning_red(speed_mps=12.0, yellow_at_s=1.0, red_at_s=2.0).observation()
    assert rank_scorer.score(green, plans).tlc.tolist() == [1.0, 1.0]
    red = light_turning_red(speed_mps=12.0, yellow_at_s=0.0, red_at_s=0.0).observation()
    assert rank_scorer.score(red, plans).tlc.tolist() == [0.0, 1.0]


def test_rank_mode_yellow_is_red_only_with_room_to_stop(rank_scorer):
    # 27.6 m to the line; at 3 m/s² stopping takes 12²/6 = 24 m (room), 14²/6 = 32.7 m (none)
    room = light_turning_red(speed_mps=12.0, yellow_at_s=0.0, red_at_s=4.5).observation()
    assert rank_scorer.score(room, constant_speed_plan(12.0)[None]).tlc[0] == 0.0
    committed = light_turning_red(speed_mps=14.0, yellow_at_s=0.0, red_at_s=4.5).observation()
    assert rank_scorer.score(committed, constant_speed_plan(14.0)[None]).tlc[0] == 1.0


def test_a_box_past_the_line_at_t0_has_not_entered(scorer):
    # the ego's front is 1 m past the line at t0: the red light does not fail TLC
    lanes = [lane_from_center(1, straight(-50.0, 1.4, 0.0), successors=(2,)),
             lane_from_center(2, straight(1.4, 20.0, 0.0, 8), successors=(3,), predecessors=(1,)),
             lane_from_center(3, straight(20.0, 150.0, 0.0), predecessors=(2,))]
    half = LANE_WIDTH_M / 2
    light = TrafficLight(1, LightState.RED, np.array([[1.4, half], [1.4, -half]]))
    scene = make_scene("past_the_line", lanes, (1, 2, 3), straight(-50.0, 150.0, 0.0), 8.0, lights=(light,))
    assert scorer.score(scene, constant_speed_plan(8.0)[None]).tlc[0] == 1.0


def test_a_crossing_roads_red_light_does_not_count(scorer):
    """The ego crosses, on green, the junction lane of a crossing road whose light is red: that lane is
    no route-direction lane, so its light is not the ego's (NAVSIM counts on-route lane connectors only)."""
    ego_lanes = [lane_from_center(1, straight(-50.0, 33.0, 0.0), successors=(2,)),
                 lane_from_center(2, straight(33.0, 47.0, 0.0, 8), successors=(3,), predecessors=(1,)),
                 lane_from_center(3, straight(47.0, 150.0, 0.0), predecessors=(2,))]
    ys = np.linspace(-60.0, -7.0, 30)
    approach = lane_from_center(5, np.column_stack([np.full_like(ys, 40.0), ys]), successors=(4,))
    ys = np.linspace(-7.0, 60.0, 30)
    crossing = lane_from_center(4, np.column_stack([np.full_like(ys, 40.0), ys]), predecessors=(5,))
    half = LANE_WIDTH_M / 2
    theirs = TrafficLight(5, LightState.RED, np.array([[40.0 - half, -7.0], [40.0 + half, -7.0]]))
    scene = make_scene("crossing_red", [*ego_lanes, approach, crossing], (1, 2, 3), straight(-50.0, 150.0, 0.0), 12.0,
                       lights=(theirs,), intersection_ids=frozenset({2, 4}))
    table = scorer.score(scene, constant_speed_plan(12.0)[None])
    assert table.states.xy_m[0, -1, 0] > 45.0, "the plan crosses lane 4"
    assert table.tlc[0] == 1.0
    ours = TrafficLight(1, LightState.RED, np.array([[33.0, half], [33.0, -half]]))
    mine = make_scene("crossing_red", [*ego_lanes, approach, crossing], (1, 2, 3), straight(-50.0, 150.0, 0.0), 12.0,
                      lights=(ours,), intersection_ids=frozenset({2, 4}))
    assert scorer.score(mine, constant_speed_plan(12.0)[None]).tlc[0] == 0.0


@pytest.mark.parametrize("mode", ["rank", "eval"])
def test_pdm_proposals_stop_at_a_red_lights_line(mode):
    """Every proposal stays a minimum gap behind the line, and the fastest centred one is a scalar IDM
    whose leader is a stopped car with its rear on the stop line (known answer)."""
    scene = light_turning_red(speed_mps=10.0, yellow_at_s=0.0, red_at_s=0.0)
    scorer = EPDMScorer(mode=mode)
    ctx = scorer.context(scene if mode == "eval" else scene.observation())
    props, idm = ctx.proposals, scorer.config.reference.idm
    assert np.all(props.dense_xyh[..., 0] + FRONT_M <= LINE_X_M - idm.min_gap_m + 1e-6)
    k = int(np.argmax(np.where(props.lateral_offset_m == 0.0, props.target_speed_mps, -1.0)))
    s, v, target = float(ctx.route.project(np.zeros((1, 2)))[0]), 10.0, float(props.target_speed_mps[k])
    line_s = float(ctx.route.project(np.array([[LINE_X_M, 0.0]]))[0])
    expected = [s]
    for _ in range(40):
        s_star = idm.min_gap_m + max(0.0, v * idm.headway_s + v * v / (2 * np.sqrt(idm.accel_max_mps2 * idm.decel_mps2)))
        gap = line_s - FRONT_M - s
        accel = idm.accel_max_mps2 * (1 - (v / target) ** idm.exponent - (s_star / gap) ** 2)
        v = max(0.0, v + min(max(accel, -idm.decel_mps2), idm.accel_max_mps2) * 0.1)
        s += v * 0.1
        expected.append(s)
    np.testing.assert_allclose(ctx.route.project(props.dense_xyh[k, :, :2]), expected, atol=1e-9)
    assert v < 3.0 and expected[-1] - expected[0] + FRONT_M > LINE_X_M - 6.0, "it slows to the line"


def test_pdm_proposals_drive_on_at_green_and_committed_yellow(rank_scorer):
    for scene in (light_turning_red(speed_mps=12.0, yellow_at_s=1.0, red_at_s=2.0),      # green at t0
                  light_turning_red(speed_mps=14.0, yellow_at_s=0.0, red_at_s=4.5)):     # yellow, no room
        props = rank_scorer.context(scene.observation()).proposals
        assert props.dense_xyh[:, -1, 0].max() + FRONT_M > LINE_X_M + 10.0


def test_pdm_closed_stops_for_the_red_light_and_passes_tlc(scorer):
    scene = light_turning_red(speed_mps=12.0, yellow_at_s=0.0, red_at_s=0.0)
    plan = PDMClosedPlanner().plan(scene)
    judged = scorer.score(scene, plan[None])
    assert judged.tlc[0] == 1.0 and judged.nc[0] == 1.0 and judged.dac[0] == 1.0
    assert judged.states.xy_m[0, :, 0].max() + FRONT_M < LINE_X_M


def test_red_light_queue_is_an_obstacle_as_well():
    """The stop and a leader combine: behind a car waiting at the line the proposals stop behind the car."""
    scene = light_turning_red(speed_mps=10.0, yellow_at_s=0.0, red_at_s=0.0)
    from dataclasses import replace
    from hybridplan.data.synthetic import _agent_tracks
    agents, futures = _agent_tracks([AgentSpec((LINE_X_M - 3.5, 0.0))])
    scene = replace(scene, agents=agents, truth=replace(scene.truth, agent_futures=futures))
    props = EPDMScorer(mode="rank").context(scene.observation()).proposals
    centred = props.lateral_offset_m == 0.0
    assert np.all(props.dense_xyh[centred, :, 0] + FRONT_M <= LINE_X_M - 3.5 - 2.25 - 1.0 + 1e-6)
