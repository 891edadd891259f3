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
