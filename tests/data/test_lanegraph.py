"""Lane tracing through an intersection whose lanelets overlap (hand-built junction, known answers)."""

import numpy as np

from hybridplan.data.synthetic import lane_from_center, straight
from hybridplan.lanegraph import LaneIndex, LaneTrace, through_intersections, trace_lanes


def _junction():
    """Approach 1 (x < 0) → straight connector 10 → exit 2 (x > 20); connector 11 turns left from 1 to
    exit 3; connector 20 of a crossing approach runs along x from -5 to 25 just beside connector 10."""
    arc = np.linspace(0, np.pi / 2, 20)
    lanes = [
        lane_from_center(1, straight(-50.0, 0.0, 0.0), successors=(10, 11)),
        lane_from_center(10, straight(0.0, 20.0, 0.0, 11), predecessors=(1,), successors=(2,)),
        lane_from_center(11, np.column_stack([20 * np.sin(arc), 20 * (1 - np.cos(arc))]), predecessors=(1,),
                         successors=(3,)),
        lane_from_center(2, straight(20.0, 80.0, 0.0), predecessors=(10,)),
        lane_from_center(3, np.column_stack([np.full(11, 20.0), np.linspace(20.0, 60.0, 11)]), predecessors=(11,)),
        lane_from_center(20, straight(-5.0, 25.0, 1.0, 16), successors=(21,)),
        lane_from_center(21, straight(25.0, 60.0, 1.0), predecessors=(20,)),
    ]
    return {lane.id: lane for lane in lanes}, {10, 11, 20}


def test_a_hop_onto_a_crossing_connector_is_replaced_by_the_linking_one():
    lanes, inside = _junction()
    xy = np.column_stack([np.linspace(-10.0, 40.0, 51), np.full(51, 0.3)])
    hopped = LaneTrace([1, 20, 10, 2], [xy[0], xy[10], xy[18], xy[30]], 0, [0, 10, 18, 30])
    fixed = through_intersections(lanes, hopped, xy, inside)
    assert fixed.lane_ids == [1, 10, 2] and fixed.move_index == [0, 10, 30]
    np.testing.assert_array_equal(fixed.move_points[1], xy[10])


def test_runs_at_the_ends_and_a_trace_wholly_inside():
    lanes, inside = _junction()
    arc = np.linspace(0, np.pi / 2, 30)
    left = np.column_stack([20 * np.sin(arc), 20 * (1 - np.cos(arc))])
    ends_inside = through_intersections(lanes, LaneTrace([1, 20], [left[0], left[3]], 0, [0, 3]), left, inside)
    assert ends_inside.lane_ids == [1, 11]                      # the successor of 1 the path follows
    along = np.column_stack([np.linspace(1.0, 40.0, 40), np.full(40, 0.5)])
    starts_inside = through_intersections(lanes, LaneTrace([20, 10, 2], [along[0], along[4], along[20]], 0,
                                                           [0, 4, 20]), along, inside)
    assert starts_inside.lane_ids == [10, 2]                    # the connector that leads to 2
    straight_path = np.column_stack([np.linspace(1.0, 19.0, 19), np.zeros(19)])
    wholly = through_intersections(lanes, LaneTrace([20, 11], [straight_path[0], straight_path[5]], 0, [0, 5]),
                                   straight_path, inside)
    assert wholly.lane_ids == [10]


def test_a_clean_trace_is_unchanged():
    lanes, inside = _junction()
    xy = np.column_stack([np.linspace(-10.0, 40.0, 51), np.zeros(51)])
    trace = trace_lanes(LaneIndex(lanes.values()), xy, np.zeros(51))
    assert trace.lane_ids == [1, 10, 2]
    assert through_intersections(lanes, trace, xy, inside) == trace


def test_route_never_starts_on_a_lane_running_against_the_ego():
    """Issue #15: with the map shifted so the ego stands in the oncoming lane, the route starts on the
    aligned lane beside it, never on the one that runs the other way."""
    from hybridplan.data.synthetic import lane_from_center, straight
    from hybridplan.lanegraph import LaneIndex, route_from_command
    from hybridplan.scene import Command

    forward = lane_from_center(1, straight(-50.0, 50.0, 0.0))
    backward = lane_from_center(2, straight(50.0, -50.0, 3.5))
    index = LaneIndex([forward, backward])
    assert index.best_lane(np.array([0.0, 3.5]), 0.0) == 1, "the aligned lane within reach"
    assert index.best_lane(np.array([0.0, 3.5]), np.pi) == 2
    assert index.best_lane(np.array([0.0, 9.0]), 0.0) is None, "nothing aligned nearby: no route"
    assert index.best_lane(np.array([0.0, 0.0]), 2 * np.pi - 0.1) == 1, "heading differences are wrapped"
    route = route_from_command(index.by_id, index, np.array([0.0, 3.5]), 0.0, Command.STRAIGHT, 50.0)
    assert route.lane_ids[0] == 1
    only_back = LaneIndex([backward])
    assert route_from_command(only_back.by_id, only_back, np.array([0.0, 3.5]), 0.0, Command.STRAIGHT, 50.0) is None
