"""Known answers for the rules taken from NAVSIM v2's code where it departs from the spec (docs/scoring.md)."""

from dataclasses import replace

import numpy as np
import pytest

from hybridplan.data.synthetic import LANE_WIDTH_M, AgentSpec, lane_from_center, make_scene, straight, straight_road
from hybridplan.scene import AGENT_FUTURE_STEPS, AgentFutures, Agents, AgentType
from hybridplan.scoring import EPDMScorer, apply_human_filter
from hybridplan.scoring.agents import AgentTracks
from hybridplan.scoring.collision import (CollisionInputs, CollisionType, classify, first_counted_ttc_hits,
                                          ttc_counts)
from hybridplan.scoring.comfort import extended_comfort_series, two_frame_comfort
from hybridplan.scoring.config import CollisionConfig, ExtendedComfortConfig, TTCConfig
from hybridplan.scoring.geometry import map_edge_starts
from hybridplan.metrics import HUMAN_FILTERED
from hybridplan.sim.simulate import SimulatedStates

from scoring_helpers import braking_plan, constant_speed_plan

T_S = np.arange(AGENT_FUTURE_STEPS) * 0.1
REAR_M = 0.282 * 4.8
"""Box centre to rear axle of the synthetic ego (configs/scoring.yaml: 0.282 × length)."""


# ---------------------------------------------------------------- human filter
def test_human_filter_never_masks_ep_or_hc(scorer):
    """NAVSIM scores the human alone (EP self-normalised, never 0) and without its past (HC 1)."""
    assert HUMAN_FILTERED == ("nc", "dac", "ddc", "tlc", "ttc", "lk")
    parked = straight_road(speed_mps=0.0)                  # the human stands; the references drive 12 m
    human = scorer.score_human(parked)
    assert human.ep[0] == 0.0
    table = scorer.score(parked, np.zeros((1, 8, 3)))
    assert table.ep[0] == 0.0
    assert apply_human_filter(table, human, scorer.config.weights).ep[0] == 0.0
    braking = straight_road(speed_mps=12.0, accel_mps2=-6.0)   # the human brakes at 6 m/s²: HC 0
    human = scorer.score_human(braking)
    assert human.hc[0] == 0.0
    table = scorer.score(braking, braking_plan(12.0, 6.0)[None])
    filtered = apply_human_filter(table, human, scorer.config.weights)
    assert table.hc[0] == 0.0 and filtered.hc[0] == 0.0


# ---------------------------------------------------------------- DDC
def _lane_change_plan(speed, y_target, t_move=1.0):
    t = np.arange(1, 9) * 0.5
    return np.column_stack([speed * t, y_target * np.clip(t / t_move, 0, 1), np.zeros(8)])


@pytest.mark.parametrize("linked", [False, True])
def test_ddc_counts_every_state_outside_the_route_direction_lanes(scorer, linked):
    """NAVSIM's ONCOMING is "the centre is in no lane of the route's roadblocks": a parallel lane that
    is not a same-direction neighbour of the route counts, 3.5 s at 10 m/s in it fails DDC."""
    links = {"left_id": 5} if linked else {}
    lanes = [lane_from_center(1, straight(-50.0, 150.0, 0.0), **links),
             lane_from_center(5, straight(-50.0, 150.0, LANE_WIDTH_M), **({"right_id": 1} if linked else {}))]
    scene = make_scene("parallel", lanes, (1,), lanes[0].center_xy_m, speed_mps=10.0)
    table = scorer.score(scene, _lane_change_plan(10.0, LANE_WIDTH_M)[None])
    assert table.dac[0] == 1.0
    assert table.ddc[0] == (1.0 if linked else 0.0)
    assert table.oncoming[0].sum() == (0 if linked else table.oncoming[0, 15:].sum())


def test_ddc_counts_the_centre_off_the_road(scorer):
    scene = straight_road(n_lanes=1)
    table = scorer.score(scene, _lane_change_plan(10.0, 8.0, t_move=2.0)[None])
    centre_off = np.abs(table.states.xy_m[0, :, 1]) > LANE_WIDTH_M / 2
    assert centre_off.sum() > 10
    np.testing.assert_array_equal(table.oncoming[0], centre_off)
    assert table.ddc[0] == 0.0


def test_ddc_skips_intersection_states(scorer):
    route_lane = lane_from_center(1, straight(-50.0, 150.0, -LANE_WIDTH_M), left_id=2, left_same_direction=False)
    wrong = lane_from_center(2, straight(150.0, -50.0, 0.0), left_id=1, left_same_direction=False)
    path = straight(-50.0, 150.0, 0.0)
    for inter, expect in ((frozenset(), 0.0), (frozenset({2}), 1.0)):
        scene = make_scene("wrong_way", [route_lane, wrong], (1,), path, speed_mps=7.0, intersection_ids=inter)
        assert scorer.score(scene, constant_speed_plan(7.0)[None]).ddc[0] == expect


# ---------------------------------------------------------------- EC
def test_extended_comfort_features_of_polynomial_states():
    """Savitzky-Golay filters of order 2 reproduce constants and quadratics: the features are exact
    (the acceleration magnitude |a| of a decelerating run included)."""
    n, dt = 36, 0.1
    t = np.arange(n) * dt
    accel = np.stack([np.full(n, -1.5), np.full(n, 0.8)])
    heading = np.stack([0.3 * t + 0.25 * t ** 2, np.full(n, 0.1)])
    f = extended_comfort_series(accel, heading, dt)
    np.testing.assert_allclose(f["accel_mps2"], np.stack([np.full(n, 1.5), np.full(n, 0.8)]), atol=1e-12)
    np.testing.assert_allclose(f["jerk_mps3"], 0.0, atol=1e-10)
    np.testing.assert_allclose(f["yaw_rate_radps"], np.stack([0.3 + 0.5 * t, np.zeros(n)]), atol=1e-10)
    np.testing.assert_allclose(f["yaw_accel_radps2"], np.stack([np.full(n, 0.5), np.zeros(n)]), atol=1e-9)


def _states(accel, heading, xy=None):
    k, n = accel.shape
    xy = np.zeros((k, n, 2)) if xy is None else xy
    z = np.zeros((k, n))
    return SimulatedStates(xy, heading, z, accel, z, z, xy, heading, 0.1)


def test_two_frame_comfort_reads_state_accelerations_on_the_common_states():
    cfg = ExtendedComfortConfig()
    heading = np.zeros((1, 41))
    prev = np.full((1, 41), 1.0)
    prev[0, :5] = 6.0                            # before the common time: cut away before filtering
    # current accelerations 1.0, 1.6, 1.8 over their first 36 states (common with the previous run's last 36)
    current = np.stack([np.full(41, 1.0), np.full(41, 1.6), np.full(41, 1.8)])
    ec = two_frame_comfort(_states(current, np.zeros((3, 41))), _states(prev, heading), cfg)
    assert ec.tolist() == [1.0, 1.0, 0.0]         # |Δa| = 0, 0.6 ≤ 0.7, 0.8 > 0.7
    # positions play no part: the same accelerations over different paths
    wiggle = np.stack([np.column_stack([10 * T_S, 0.3 * np.sin(5 * T_S)])])
    assert two_frame_comfort(_states(current[:1], np.zeros((1, 41)), wiggle), _states(prev, heading), cfg)[0] == 1.0


# ---------------------------------------------------------------- TTC and NC geometry
def _inputs(agent_xy, agent_speed=5.0, agent_type=AgentType.CAR, ttc_area=False, ego_speed=10.0, first_speed=None):
    """One candidate at the origin heading +x (rear axle REAR_M behind) for 41 steps, one agent at `agent_xy`."""
    ego = np.zeros((1, AGENT_FUTURE_STEPS, 3))
    speed = np.full((1, AGENT_FUTURE_STEPS), agent_speed)
    if first_speed is not None:
        speed[0, 0] = first_speed
    ag = AgentTracks(np.array([int(agent_type)]), np.array([4.5]), np.array([1.8]),
                     np.broadcast_to(np.asarray(agent_xy, dtype=float), (1, AGENT_FUTURE_STEPS, 2)).copy(),
                     np.zeros((1, AGENT_FUTURE_STEPS)), speed, np.ones((1, AGENT_FUTURE_STEPS), bool))
    rear = np.broadcast_to([-REAR_M, 0.0], (1, AGENT_FUTURE_STEPS, 2)).copy()
    area = np.full((1, AGENT_FUTURE_STEPS), ttc_area)
    return CollisionInputs(ego, rear, np.full((1, AGENT_FUTURE_STEPS), ego_speed), 4.8, 1.9,
                           np.zeros((1, AGENT_FUTURE_STEPS), bool), area, ag)


def _ttc_count(inp):
    z = np.zeros(1, dtype=np.int64)
    return bool(ttc_counts(inp, z, z, z, z, TTCConfig(), 150.0)[0])


def test_ttc_counts_agents_within_30_degrees_of_the_rear_axle_heading():
    dx = 3.0
    at = {deg: (dx - REAR_M, dx * np.tan(np.radians(deg))) for deg in (25.0, 35.0)}
    assert _ttc_count(_inputs(at[25.0]))                 # 25° from the rear axle, 40° from the box centre
    assert not _ttc_count(_inputs(at[35.0]))
    assert _ttc_count(_inputs(at[35.0], ttc_area=True))  # in an intersection / multiple lanes: not behind is enough
    assert not _ttc_count(_inputs((-8.0, 1.0), ttc_area=True))
    assert not _ttc_count(_inputs(at[25.0], ego_speed=0.001))


def test_rear_collision_is_measured_from_the_rear_axle():
    # 158° from the box centre, 144° from the rear axle: not behind, so a lateral collision
    inp = _inputs((-3.0, 1.2))
    assert classify(inp, 0, 0, 0, CollisionConfig()) == CollisionType.LATERAL
    assert classify(_inputs((-6.0, 0.5)), 0, 0, 0, CollisionConfig()) == CollisionType.REAR


def test_stopped_track_is_read_at_the_first_recorded_step():
    """nuPlan's stopped-track test reads the object as first seen (0.05 m/s): a car that stood at t0 is a
    stopped track even when it moves at the collision step, and one that moved at t0 is not."""
    cfg = CollisionConfig()
    assert classify(_inputs((-6.0, 0.5), first_speed=0.0), 0, 5, 0, cfg) == CollisionType.STOPPED_TRACK
    assert classify(_inputs((-6.0, 0.5), agent_speed=0.0, first_speed=3.0), 0, 5, 0, cfg) == CollisionType.REAR
    assert classify(_inputs((-6.0, 0.5), first_speed=0.04), 0, 5, 0, cfg) == CollisionType.STOPPED_TRACK


def test_unknown_objects_are_static_objects():
    """NAVSIM: every object that is not a vehicle, bicycle or pedestrian is a static object (a stopped
    track, NC 0.5), whatever its speed; motorcycles count as vehicles."""
    cfg = CollisionConfig()
    assert classify(_inputs((-6.0, 0.5), agent_type=AgentType.UNKNOWN), 0, 5, 0, cfg) == CollisionType.STOPPED_TRACK
    assert classify(_inputs((-6.0, 0.5), agent_type=AgentType.MOTORCYCLE), 0, 5, 0, cfg) == CollisionType.REAR


def test_ttc_ignores_an_agent_after_its_first_uncounted_hit():
    kk = np.array([0, 0, 1, 1, 2])
    ss = np.array([2, 5, 2, 5, 7])
    aa = np.array([0, 0, 1, 0, 3])
    counted = np.array([False, True, False, True, True])
    ttc, step = first_counted_ttc_hits(kk, ss, aa, counted, lambda i: True, 3)
    assert ttc.tolist() == [1.0, 0.0, 0.0] and step.tolist() == [-1, 5, 7]
    # a pair that is no FCL hit does not ignore its agent
    ttc, step = first_counted_ttc_hits(kk, ss, aa, counted, lambda i: i != 0, 3)
    assert ttc.tolist() == [0.0, 0.0, 0.0] and step.tolist() == [5, 5, 7]



# ---------------------------------------------------------------- road users
def test_vulnerable_road_users_at_fault_collisions_score_zero(scorer):
    # a pedestrian crossing 15 m ahead meets the front bumper of a 5 m/s plan (0.5 m per step: the 0.6 m box
    # cannot slip between two steps' bumpers), and one standing in the lane is a stopped track
    walker = straight_road(n_lanes=1, speed_mps=5.0,
                           agents=[AgentSpec((15.0, -3.0), heading_rad=np.pi / 2, speed_mps=1.2,
                                             type=AgentType.PEDESTRIAN, length_m=0.6, width_m=0.6)])
    table = scorer.score(walker, constant_speed_plan(5.0)[None])
    assert table.collisions.kind[0, 0] == CollisionType.FRONT and table.nc[0] == 0.0
    assert scorer.score(walker, braking_plan(5.0, 3.0)[None]).nc[0] == 1.0
    standing = straight_road(n_lanes=1, agents=[AgentSpec((25.0, 0.3), type=AgentType.PEDESTRIAN, length_m=0.6,
                                                          width_m=0.6)])
    table = scorer.score(standing, constant_speed_plan(10.0)[None])
    assert table.collisions.kind[0, 0] == CollisionType.STOPPED_TRACK and table.nc[0] == 0.0
    cyclist = straight_road(n_lanes=1, agents=[AgentSpec((25.0, 0.0), speed_mps=3.0, type=AgentType.BICYCLE,
                                                         length_m=1.8, width_m=0.7)])
    table = scorer.score(cyclist, constant_speed_plan(10.0)[None])
    assert table.collisions.kind[0, 0] == CollisionType.FRONT and table.nc[0] == 0.0
    unknown = straight_road(n_lanes=1, agents=[AgentSpec((25.0, 0.0), speed_mps=3.0, type=AgentType.UNKNOWN)])
    table = scorer.score(unknown, constant_speed_plan(10.0)[None])
    assert table.collisions.kind[0, 0] == CollisionType.STOPPED_TRACK and table.nc[0] == 0.5


# ---------------------------------------------------------------- the agent set
def _other(xy, appear_step, kind=AgentType.CAR):
    """One recorded object standing at `xy` from `appear_step` on (unseen by the planner at t0)."""
    valid = np.arange(AGENT_FUTURE_STEPS) >= appear_step
    agents = Agents(np.array([99]), np.array([int(kind)]), np.array([xy], dtype=float), np.zeros(1),
                    np.array([4.5]), np.array([1.8]), np.zeros((1, 2)))
    futures = AgentFutures(np.broadcast_to(np.asarray(xy, dtype=float), (1, AGENT_FUTURE_STEPS, 2)).copy(),
                           np.zeros((1, AGENT_FUTURE_STEPS)), np.zeros((1, AGENT_FUTURE_STEPS, 2)), valid[None])
    return agents, futures


@pytest.mark.parametrize("xy, appear_step, speed", [((30.0, 0.0), 20, 10.0), ((95.0, 0.0), 0, 25.0)])
def test_eval_scores_objects_that_appear_after_t0_or_beyond_the_observation_radius(scorer, rank_scorer, xy,
                                                                                  appear_step, speed):
    base = straight_road(n_lanes=1, speed_mps=speed)
    agents, futures = _other(xy, appear_step)
    scene = replace(base, truth=replace(base.truth, other_agents=agents, other_futures=futures))
    plan = constant_speed_plan(speed)[None]
    assert scorer.score(base, plan).nc[0] == 1.0
    table = scorer.score(scene, plan)
    assert table.nc[0] == 0.0 and table.collisions.first_step[0, 0] >= appear_step
    assert rank_scorer.score(scene.observation(), plan).nc[0] == 1.0, "the planner never sees it"


# ---------------------------------------------------------------- map edge at lane starts
def test_a_box_across_the_upstream_crop_line_is_on_the_road():
    """A car queued at the upstream edge of the map: its rear sticks out before the first lane's start."""
    cropped = [lane_from_center(1, straight(-1.0, 150.0, 0.0))]
    added = [lane_from_center(0, straight(-50.0, -10.0, -LANE_WIDTH_M), successors=(1,)),
             lane_from_center(1, straight(-10.0, 150.0, -LANE_WIDTH_M), predecessors=(0,), left_id=2),
             lane_from_center(2, straight(-1.0, 150.0, 0.0), right_id=1)]
    assert map_edge_starts(cropped) == {1} and map_edge_starts(added) == {0}
    scorer = EPDMScorer(mode="eval")
    crop = make_scene("crop_start", cropped, (1,), straight(-50.0, 150.0, 0.0), speed_mps=0.0)
    table = scorer.score(crop, np.zeros((1, 8, 3)))
    assert table.dac[0] == 1.0 and table.lk[0] == 1.0
    assert scorer.context(crop).route.centerline_xy_m[0, 0] == pytest.approx(-101.0)
    real = make_scene("added_lane", added, (2,), straight(-50.0, 150.0, 0.0), speed_mps=0.0)
    assert scorer.score(real, np.zeros((1, 8, 3))).dac[0] == 0.0, "a lane added beside a lane really begins"
    off = EPDMScorer({"area": {"map_edge_extension_m": 0.0}}, mode="eval")
    assert off.score(crop, np.zeros((1, 8, 3))).dac[0] == 0.0
