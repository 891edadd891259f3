import numpy as np
import pytest

from hybridplan.data import synthetic
from hybridplan.scene import Command, LightState


@pytest.mark.parametrize("name", list(synthetic.ALL_BUILDERS))
def test_every_builder_gives_a_consistent_scene(name):
    scene = synthetic.ALL_BUILDERS[name]()
    assert scene.ego.history_xy_m[-1] == pytest.approx([0.0, 0.0])
    assert scene.ego.history_heading_rad[-1] == pytest.approx(0.0)
    assert scene.truth.ego_future_xyh.shape == (8, 3)
    assert scene.observation().truth is None
    assert scene.truth.route.lane_ids[0] in {lane.id for lane in scene.map.lanes}


def test_straight_road_future_is_constant_speed():
    scene = synthetic.straight_road(speed_mps=10.0)
    np.testing.assert_allclose(scene.truth.ego_future_xyh[:, 0], np.arange(1, 9) * 5.0)
    np.testing.assert_allclose(scene.ego.history_xy_m[:, 0], [-15, -10, -5, 0])


def test_lead_vehicle_brakes_to_a_stop():
    scene = synthetic.lead_vehicle_braking(gap_m=20.0, speed_mps=12.0, brake_mps2=-5.0)
    xs = scene.truth.agent_futures.xy_m[0, :, 0]
    assert xs[0] == pytest.approx(24.7)
    assert xs[-1] == pytest.approx(24.7 + 12.0 ** 2 / 10.0)   # stops after v^2 / 2b
    assert scene.truth.agent_futures.velocity_mps[0, -1, 0] == 0.0


def test_fixture_specifics():
    assert synthetic.curve().command == Command.LEFT
    assert synthetic.red_light().map.traffic_lights[0].state == LightState.RED
    onc = synthetic.oncoming_lane()
    assert not onc.map.lane(1).left_same_direction
    assert onc.agents.velocity_mps[0, 0] < 0
    assert synthetic.junction_crossing().map.intersection_lane_ids == {2, 4}


def test_light_turning_red_truth_goes_green_yellow_red():
    scene = synthetic.light_turning_red(yellow_at_s=1.0, red_at_s=2.5)
    assert scene.map.traffic_lights[0].state == LightState.GREEN      # what the planner sees at t0
    states = scene.truth.light_states[0]
    assert list(states[:10]) == [LightState.GREEN] * 10
    assert list(states[10:25]) == [LightState.YELLOW] * 15
    assert list(states[25:]) == [LightState.RED] * 16
    np.testing.assert_array_equal(scene.light_states_at(np.array([0, 9, 10, 24, 25, 40]))[0], [2, 2, 1, 1, 0, 0])
    held = scene.observation().light_states_at(np.arange(41))
    assert np.all(held == LightState.GREEN)


def test_red_or_yellow_ahead_rule():
    from hybridplan.data import red_or_yellow_ahead
    from hybridplan.data.synthetic import _light_layout, make_scene, straight
    from hybridplan.scene import TrafficLight

    assert red_or_yellow_ahead(synthetic.light_turning_red())
    assert red_or_yellow_ahead(synthetic.red_light(state=LightState.YELLOW))
    assert not red_or_yellow_ahead(synthetic.red_light(state=LightState.GREEN))
    lanes, line = _light_layout()
    behind = TrafficLight(1, LightState.RED, line - [40.0, 0.0])       # on the route, but 10 m behind the ego
    off_route = TrafficLight(3, LightState.RED, line + [20.0, 0.0])
    scene = make_scene("behind", lanes, (1, 2), straight(-50.0, 45.0, 0.0), lights=(behind,))
    assert not red_or_yellow_ahead(scene)
    scene = make_scene("off_route", lanes, (1, 2), straight(-50.0, 45.0, 0.0), lights=(off_route,))
    assert not red_or_yellow_ahead(scene)
