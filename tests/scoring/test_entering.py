"""Cars that may enter the map at its entry lanes (rank mode): a hand-built crossing with known timing
(`synthetic.entry_crossing`: a car entering lane 2 at t0 at 8.8 m/s reaches the ego's road at 2.84 s)."""

import numpy as np
import pytest

from hybridplan.data.synthetic import entry_crossing, lane_from_center, make_scene, straight
from hybridplan.scene import LightState, TrafficLight
from hybridplan.scoring import EPDMScorer
from hybridplan.scoring.config import EnteringConfig
from hybridplan.scoring import AgentTracks
from hybridplan.scoring.entering import entering_agents, entry_lanes, stopped_at_ego

from scoring_helpers import braking_plan, constant_speed_plan

SPEED_MPS = 8.8      # EnteringConfig's default


def crossing_entry(entry_ids=frozenset({2}), lights=()):
    return entry_crossing(10.0, entry_ids, lights).observation()


def test_one_car_per_entry_lane_at_its_start_heading_along_it():
    scene = crossing_entry()
    cars = entering_agents(scene.map, EnteringConfig())
    assert len(cars) == 1
    np.testing.assert_allclose(cars.xy_m[0], [20.0, -25.0])
    assert cars.heading_rad[0] == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(cars.velocity_mps[0], [0.0, SPEED_MPS], atol=1e-9)
    assert cars.id[0] < 0                                              # never a track id
    assert len(entering_agents(crossing_entry(entry_ids=()).map, EnteringConfig())) == 0


def test_a_red_or_yellow_light_on_the_entry_lane_holds_its_car_back():
    line = np.array([[18.0, -10.0], [22.0, -10.0]])
    for state, cars in ((LightState.RED, 0), (LightState.YELLOW, 0), (LightState.GREEN, 1)):
        scene = crossing_entry(lights=(TrafficLight(2, state, line),))
        assert len(entry_lanes(scene.map)) == cars
    assert len(entry_lanes(crossing_entry(lights=(TrafficLight(2, LightState.RED, line),)).map, skip_red=False)) == 1


def test_a_red_light_on_a_successor_holds_the_car_back_too():
    ego_lane = lane_from_center(1, straight(-50.0, 150.0, 0.0))
    ys = np.linspace(-25.0, -5.0, 11)
    entry = lane_from_center(2, np.column_stack([np.full_like(ys, 20.0), ys]), successors=(3,))
    ys = np.linspace(-5.0, 60.0, 27)
    inside = lane_from_center(3, np.column_stack([np.full_like(ys, 20.0), ys]), predecessors=(2,))
    line = np.array([[18.0, -5.0], [22.0, -5.0]])
    for state, cars in ((LightState.RED, 0), (LightState.GREEN, 1)):
        scene = make_scene("successor_light", [ego_lane, entry, inside], (1,), straight(-50.0, 150.0, 0.0),
                           lights=(TrafficLight(3, state, line),), entry_ids=frozenset({2}))
        assert len(entry_lanes(scene.map)) == cars


def test_an_entering_car_that_reaches_the_ego_from_behind_leaves_its_path_there():
    t = np.arange(41) * 0.1
    behind = np.stack([-20.0 + 10.0 * t, np.zeros_like(t)], axis=-1)          # catches the standing ego
    across = np.stack([np.full_like(t, 20.0), -25.0 + 8.8 * t], axis=-1)     # never near its t0 box
    tracks = AgentTracks(np.zeros(2, np.int64), np.full(2, 4.6), np.full(2, 1.9), np.stack([behind, across]),
                         np.stack([np.zeros_like(t), np.full_like(t, np.pi / 2)]), np.full((2, 41), 10.0),
                         np.ones((2, 41), bool))
    cut = stopped_at_ego(tracks, 4.7, 1.9)
    # its centre is within (4.7 + 4.6) / 2 = 4.65 m behind the ego's centre from x = -4 m, step 16, on
    assert cut.valid[0, :16].all() and not cut.valid[0, 16:].any()
    assert cut.valid[1].all()


def test_a_plan_that_crosses_the_entry_lane_after_the_earliest_entering_car_has_a_gap():
    scene = crossing_entry()
    # 10 m/s: the ego body is past x = 20 m at about 2.2 s, before any entering car (2.84 s): no conflict.
    # 5 m/s: it reaches x = 20 m after about 3.3 s, where the car entering at t0 is passing or has passed:
    # that car, or one entering a moment later, meets it.
    # Braking at 4 m/s² from 10 m/s: stops at 12.5 m, short of the crossing.
    plans = np.stack([constant_speed_plan(10.0), constant_speed_plan(5.0), braking_plan(10.0, 4.0)])
    table = EPDMScorer(mode="rank").score(scene, plans, entering=True)
    assert table.entering_gap_s[0] == np.inf
    assert 0.0 <= table.entering_gap_s[1] < 1.5
    assert table.entering_gap_s[2] == np.inf
    assert np.all(table.nc == 1.0)                                     # the entering car is no NC agent
    assert EPDMScorer(mode="rank").score(scene, plans).entering_gap_s is None          # not asked for
    none = EPDMScorer(mode="rank").score(crossing_entry(entry_ids=()), plans, entering=True)
    assert np.all(none.entering_gap_s == np.inf)                       # no entry seen: no entering car
    with pytest.raises(ValueError, match="rank-mode"):
        EPDMScorer(mode="eval").score(make_scene("e", [lane_from_center(1, straight(-50.0, 150.0, 0.0))], (1,),
                                                 straight(-50.0, 150.0, 0.0)), plans, entering=True)
